/* d2d_zero_pad_hwc (d2d_kernels.h): the zero padding of a conv tile's input landed in L1. */
#include "d2d_kernels_internal.h"

#if defined(D2D_USE_XPULP) && defined(D2D_XPULP_IMPL_INSN) /* GAP8 with Debian GCC: d2d_xpulp.h's hardware loop */
#define ZERO_WORDS(d, n) d2d_zero_words((d), (n))
#else /* host, rv32, the GAP toolchain */
#define ZERO_WORDS(d, n) zero_words((d), (n))
static void zero_words(uint32_t *d, int32_t n)
{
    for (int32_t i = 0; i < n; i++)
        d[i] = 0;
}
#endif

void d2d_zero_pad_hwc(const d2d_tile_geom_t *g, uint8_t *x, int core_id, int n_cores)
{
    const int32_t left = g->pad_left * g->in_c / 4, right = g->pad_right * g->in_c / 4;
    const int32_t pitch = left + g->in_w * g->in_c / 4 + right; /* words of a padded row */
    const int32_t top = g->pad_top, bottom = g->pad_top + g->in_h;
    uint32_t *row = (uint32_t *)(void *)x;
    int32_t r, r_end;
    /* this core's rows: a padding row is all zeros, a tile row has its two ends zeroed */
    d2d_split(g->pad_top + g->in_h + g->pad_bottom, core_id, n_cores, &r, &r_end);
    for (row += r * pitch; r < r_end; r++, row += pitch) {
        if (r < top || r >= bottom) {
            ZERO_WORDS(row, pitch);
        } else {
            ZERO_WORDS(row, left);
            ZERO_WORDS(row + pitch - right, right);
        }
    }
}
