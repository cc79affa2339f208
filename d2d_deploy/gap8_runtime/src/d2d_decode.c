/* d2d_decode.c -- the FCNN head decode (ir.py decode): sigmoid lookup tables, then the
 * position-weighted barycentre (u, v), depth and LED in fixed point, on n_cores cores.
 *
 * Each core sums its contiguous share of the cells (d2d_split) into its d2d_decode_sums_t;
 * after a barrier the last core adds the shares up and divides. Why the last core: on
 * host/rv32 the fork calls the core ids one after the other and d2d_barrier is a no-op, so
 * core n_cores - 1 is the one that runs after every share is written; on GAP8 the barrier
 * orders it.
 * The coordinates enter through their cell indices: a cell centre is (2 * cell_px * k +
 * cell_px - 1) half pixels (ir.py), so sum P * u2 = 2 * cell_px * sum P * j + (cell_px - 1) * S,
 * likewise v with the row i; only sum P * j and sum P * i are accumulated.
 * Bounds (why the inner loop may sum in int32): a cell adds P, D, L <= 255 (uint8 tables),
 * P * D, P * L <= 65025 and P * k, where k is the cell's column relative to its segment's
 * first one. Cells are summed in segments of at most D2D_DECODE_SEGMENT = 2048 cells of one
 * row, so every int32 segment sum is below 2048 * 65025 = 1.3e8 and sum P * k below
 * 255 * 2048 * 2047 / 2 = 5.3e8 < 2^31; each segment is then added to the core's int64 sums
 * (with j0 * S_seg and i * S_seg in int64), so no map size overflows. Every quotient has a
 * non-negative numerator and a positive denominator, so C's truncating division is the floor
 * ir.py specifies. When no cell has position weight (S == 0) every cell weighs 1 (ir.py):
 * then S = h * w, sum j = h * w * (w - 1) / 2, sum i = w * h * (h - 1) / 2 and the depth and
 * LED sums are the unweighted ones, which each core keeps alongside. */
#include "d2d_kernels_internal.h"
#include "d2d_runtime.h"

#define D2D_DECODE_SEGMENT 2048

/* num / den for num >= 0, den > 0 (C's truncation is then the floor) whose quotient fits int32:
 * one 32-bit divu when both operands fit in 32 bits (GVSoC gap8_revc: ~30 cycles instead of
 * ~150 for libgcc's __divdi3), else the 64-bit division. */
static int32_t div_nonneg(int64_t num, int64_t den)
{
    if ((((uint64_t)num | (uint64_t)den) >> 32) == 0)
        return (int32_t)((uint32_t)num / (uint32_t)den);
    return (int32_t)(num / den);
}

void d2d_decode_s8(const int8_t *maps, uint32_t h, uint32_t w, const uint8_t *lut, int32_t d_max_mm,
                   int32_t cell_px, d2d_decode_sums_t *sums, int32_t out[4], int core_id, int n_cores)
{
    const uint8_t *const t_pos = lut + 128, *const t_depth = lut + 256 + 128, *const t_led = lut + 512 + 128;
    int64_t s = 0, pj = 0, pi = 0, pd = 0, pl = 0, d = 0, l = 0;
    int32_t cell, stop, i, j0;
    d2d_split((int32_t)(h * w), core_id, n_cores, &cell, &stop);
    i = cell / (int32_t)w;
    j0 = cell - i * (int32_t)w;
    while (cell < stop) {
        const int8_t *m = maps + (size_t)cell * 3;
        int32_t n = (int32_t)w - j0, k;
        int32_t ss = 0, sk = 0, sd = 0, sl = 0, dd = 0, ll = 0;
        if (n > stop - cell)
            n = stop - cell;
        if (n > D2D_DECODE_SEGMENT)
            n = D2D_DECODE_SEGMENT;
        for (k = 0; k < n; k++, m += 3) {
            const int32_t p = t_pos[m[0]], dv = t_depth[m[1]], lv = t_led[m[2]];
            ss += p;
            sk += p * k;
            sd += p * dv;
            sl += p * lv;
            dd += dv;
            ll += lv;
        }
        s += ss;
        pj += (int64_t)j0 * ss + sk;
        pi += (int64_t)i * ss;
        pd += sd;
        pl += sl;
        d += dd;
        l += ll;
        cell += n;
        j0 += n;
        if (j0 == (int32_t)w) {
            j0 = 0;
            i++;
        }
    }
    sums[core_id].s = s;
    sums[core_id].pj = pj;
    sums[core_id].pi = pi;
    sums[core_id].pd = pd;
    sums[core_id].pl = pl;
    sums[core_id].d = d;
    sums[core_id].l = l;
    d2d_barrier();
    if (core_id == n_cores - 1) {
        const int64_t hh = h, ww = w;
        int64_t su, sv;
        s = pj = pi = pd = pl = d = l = 0;
        for (int c = 0; c < n_cores; c++) {
            s += sums[c].s;
            pj += sums[c].pj;
            pi += sums[c].pi;
            pd += sums[c].pd;
            pl += sums[c].pl;
            d += sums[c].d;
            l += sums[c].l;
        }
        if (s == 0) {
            s = hh * ww;
            pj = hh * (ww * (ww - 1) / 2);
            pi = ww * (hh * (hh - 1) / 2);
            pd = d;
            pl = l;
        }
        su = 2 * (int64_t)cell_px * pj + (int64_t)(cell_px - 1) * s;
        sv = 2 * (int64_t)cell_px * pi + (int64_t)(cell_px - 1) * s;
        out[0] = div_nonneg(su * 128, s); /* half pixels * 128 = pixels * 256 */
        out[1] = div_nonneg(sv * 128, s);
        out[2] = div_nonneg(pd * d_max_mm, 255 * s);
        out[3] = div_nonneg(pl, s);
    }
}
