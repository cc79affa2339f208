/* d2d_decode.c -- the FCNN head decode (ir.py decode): sigmoid lookup tables, then the
 * position-weighted barycentre (u, v), depth and LED in fixed point. Sums in int64 (runs once
 * per frame); every quotient has a non-negative numerator and a positive denominator, so C's
 * truncating division is the floor ir.py specifies. When no cell has position weight (S == 0)
 * every cell weighs 1 (ir.py): the unweighted sums are kept alongside for that case. */
#include "d2d_kernels_internal.h"

void d2d_decode_s8(const int8_t *maps, uint32_t h, uint32_t w, const uint8_t *lut,
                   int32_t d_max_mm, int32_t cell_px, int32_t out[4])
{
    int64_t s = 0, su = 0, sv = 0, sd = 0, sl = 0;
    int64_t u1 = 0, v1 = 0, d1 = 0, l1 = 0; /* the same sums with every weight 1 */
    for (uint32_t i = 0; i < h; i++) {
        /* cell centre in half pixels: 2 * (cell_px * (i + 0.5) - 0.5) */
        const int64_t v2 = 2 * (int64_t)cell_px * i + cell_px - 1;
        for (uint32_t j = 0; j < w; j++) {
            const int8_t *m = maps + ((size_t)i * w + j) * 3;
            const int64_t pos = lut[m[0] + 128], depth = lut[256 + m[1] + 128], led = lut[512 + m[2] + 128];
            const int64_t u2 = 2 * (int64_t)cell_px * j + cell_px - 1;
            s += pos;
            su += pos * u2;
            sv += pos * v2;
            sd += pos * depth;
            sl += pos * led;
            u1 += u2;
            v1 += v2;
            d1 += depth;
            l1 += led;
        }
    }
    if (s == 0) {
        s = (int64_t)h * w;
        su = u1;
        sv = v1;
        sd = d1;
        sl = l1;
    }
    out[0] = (int32_t)(su * 128 / s); /* half pixels * 128 = pixels * 256 */
    out[1] = (int32_t)(sv * 128 / s);
    out[2] = (int32_t)(sd * d_max_mm / (255 * s));
    out[3] = (int32_t)(sl / s);
}
