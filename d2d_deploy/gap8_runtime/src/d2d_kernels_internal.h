/* d2d_kernels_internal.h -- helpers shared by the gap8_runtime kernel sources (not installed
 * for callers): forced inlining, typed activation loads, requantization, work split and the
 * optional Xpulp dot product (d2d_xpulp.h owns the instructions).
 *
 * Kernel variants (u8 / s8 input) are one always-inline body with a constant `sgn` argument:
 * the compiler folds it, so each exported variant has a single load instruction per element.
 * Hot bodies are instantiated once per constant set in small D2D_NOINLINE wrappers, so the
 * variants that share them (e.g. conv2d and conv1x1) do not duplicate code.
 */
#ifndef D2D_KERNELS_INTERNAL_H
#define D2D_KERNELS_INTERNAL_H

#include <stddef.h>
#include <stdint.h>

#include "d2d_kernels.h"
#include "d2d_runtime.h" /* d2d_dma_kick: the conv kernels start the tile's transfers */

#if defined(__GNUC__)
#define D2D_INLINE static inline __attribute__((always_inline))
#define D2D_NOINLINE static __attribute__((noinline))
/* hides v's value from the optimizer (no instruction) */
#define D2D_OPAQUE(v) __asm__("" : "+r"(v))
#else
#define D2D_INLINE static inline
#define D2D_NOINLINE static
#define D2D_OPAQUE(v) ((void)0)
#endif

/* Element i of an activation buffer: int8 if sgn, else uint8. */
D2D_INLINE int32_t d2d_ld(const uint8_t *p, int32_t i, int sgn)
{
    return sgn ? (int32_t)((const int8_t *)p)[i] : (int32_t)p[i];
}

/* clamp(y, lo, hi) with one unsigned compare on the common (in-range) path (unsigned, so the
 * subtraction wraps instead of overflowing). D2D_OPAQUE stops GCC from narrowing both branches
 * to the stored byte, which would cost a zero-extension on the in-range path too. */
D2D_INLINE int32_t d2d_clamp(int32_t y, int32_t lo, int32_t hi)
{
    if ((uint32_t)y - (uint32_t)lo > (uint32_t)(hi - lo)) {
        y = (y < lo) ? lo : hi;
        D2D_OPAQUE(y);
    }
    return y;
}

/* ir.py requantization; the quantizer proved kappa * acc + lambda fits int32. */
D2D_INLINE int32_t d2d_requant(int32_t acc, int32_t kappa, int32_t lambda, int32_t shift,
                               int32_t lo, int32_t hi)
{
    return d2d_clamp((kappa * acc + lambda) >> shift, lo, hi);
}

/* x / d for x >= 0 and d >= 1. With D2D_USE_XPULP (GAP8) a shift for d = 1, 2, 4 or 8 (the
 * strides and core counts every kernel call divides by), else the divider, which costs about
 * 35 cycles a division on GVSoC gap8_revc (a conv tile's setup had 18 per core, 590 cycles, on
 * the FCNN's conv2); elsewhere the division (smaller code: the rv32 ELF is the L2 code
 * reserve's measure). */
D2D_INLINE int32_t d2d_div_nonneg(int32_t x, int32_t d)
{
#ifdef D2D_USE_XPULP
    return d == 1 ? x : d == 2 ? x >> 1 : d == 4 ? x >> 2 : d == 8 ? x >> 3 : x / d;
#else
    return x / d;
#endif
}

/* The [start, stop) part of n items that core core_id of n_cores handles (ceil-sized
 * contiguous chunks; trailing cores may get nothing). */
D2D_INLINE void d2d_split(int32_t n, int core_id, int n_cores, int32_t *start, int32_t *stop)
{
    int32_t chunk = d2d_div_nonneg(n + n_cores - 1, n_cores);
    int32_t a = chunk * core_id;
    int32_t b = a + chunk;
    *start = a < n ? a : n;
    *stop = b < n ? b : n;
}

#ifdef D2D_USE_XPULP
#include "d2d_xpulp.h"
/* acc + the 4 lane products of the words a (activations: int8 lanes if sgn, else uint8) and
 * b (int8 weights); sgn is a constant, so this folds to one instruction. */
#define D2D_SDOT(acc, a, b) (sgn ? d2d_sdotsp4((acc), (a), (b)) : d2d_sdotusp4((acc), (a), (b)))

/* d2d_requant with the Xpulp clip: p.clipu when lo0 (the clamp's lower bound is 0), else
 * p.max + p.min (lo0 is a constant in every caller). */
D2D_INLINE int32_t d2d_requant_clip(int32_t acc, int32_t kappa, int32_t lambda, int32_t shift, int32_t lo,
                                    int32_t hi, int lo0)
{
    const int32_t y = d2d_add_sra(kappa * acc, lambda, shift);
    return lo0 ? d2d_clipu_r(y, hi) : d2d_clip(y, lo, hi);
}
#endif

#endif /* D2D_KERNELS_INTERNAL_H */
