/* d2d_pad_hwc (d2d_kernels.h): the zero-padded copy of a conv tile's input, in words. */
#include "d2d_kernels_internal.h"

#ifdef D2D_USE_XPULP /* the hardware loops of d2d_xpulp.h */
#define COPY_WORDS(d, s, n) d2d_copy_words((d), (s), (n))
#define ZERO_WORDS(d, n) d2d_zero_words((d), (n))
#else
#define COPY_WORDS(d, s, n) copy_words((d), (s), (n))
#define ZERO_WORDS(d, n) zero_words((d), (n))
static void copy_words(uint32_t *d, const uint32_t *s, int32_t n)
{
    for (int32_t i = 0; i < n; i++)
        d[i] = s[i];
}

static void zero_words(uint32_t *d, int32_t n)
{
    for (int32_t i = 0; i < n; i++)
        d[i] = 0;
}
#endif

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
            /* [c, a): left padding, [a, b): the row's words, [b, c_end): right padding */
            const int32_t a0 = c > left ? c : left, a = a0 < c_end ? a0 : c_end;
            const int32_t b = c_end < left + row ? c_end : left + row;
            ZERO_WORDS(d + c, a - c);
            if (b > a)
                COPY_WORDS(d + a, x + src * row + (a - left), b - a);
            i = b > a ? b : a;
        }
        ZERO_WORDS(d + i, c_end - i); /* the right padding, or a padding row */
        k += c_end - c;
        r++;
        c = 0;
    }
}
