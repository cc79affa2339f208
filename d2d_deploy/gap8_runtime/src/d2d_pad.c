/* d2d_pad_hwc (d2d_kernels.h): the zero-padded copy of a conv tile's input, in words. */
#include "d2d_kernels_internal.h"

void d2d_pad_hwc(const d2d_tile_geom_t *g, const uint8_t *in, uint8_t *out, int core_id, int n_cores)
{
    const int32_t row = g->in_w * g->in_c / 4, left = g->pad_left * g->in_c / 4;
    const int32_t out_row = left + row + g->pad_right * g->in_c / 4;
    const uint32_t *x = (const uint32_t *)(const void *)in;
    uint32_t *o = (uint32_t *)(void *)out;
    int32_t k, k_end, r, c;
    /* this core's run of the copy's words, so that the cores share it evenly whatever its rows */
    d2d_split((g->pad_top + g->in_h + g->pad_bottom) * out_row, core_id, n_cores, &k, &k_end);
    r = k / out_row;
    c = k - r * out_row;
    while (k < k_end) { /* words [c, c_end) of output row r */
        const int32_t c_end = out_row - c < k_end - k ? out_row : c + (k_end - k);
        const int32_t src = r - g->pad_top;
        uint32_t *d = o + r * out_row;
        int32_t i = c;
        if (src >= 0 && src < g->in_h) {
            const uint32_t *s = x + src * row; /* s[j]: word left + j of the row */
            const int32_t a0 = c > left ? c : left, a = a0 < c_end ? a0 : c_end;
            const int32_t b = c_end < left + row ? c_end : left + row;
            for (; i < a; i++) /* the left padding */
                d[i] = 0;
            for (; i < b; i++)
                d[i] = s[i - left];
        }
        for (; i < c_end; i++) /* the right padding, or a padding row */
            d[i] = 0;
        k += c_end - c;
        r++;
        c = 0;
    }
}
