/* d2d_linear.c -- fully connected layer over the HWC-flattened input (ir.py linear): 4 output
 * channels per pass share each input load; channels split over cores. */
#include "d2d_kernels_internal.h"

#if defined(__GNUC__) && !defined(__clang__)
/* GCC's pre-allocation scheduler hoists the unrolled loads and then spills the accumulators
 * (+40% instructions in the RV32 inner loop): allocate registers before scheduling. */
#pragma GCC optimize("no-schedule-insns")
#endif

#define D2D_STEP_4X1(i)                                                                 \
    do {                                                                                \
        const int32_t xv = d2d_ld(x, (i), sgn);                                         \
        a0 += w0[i] * xv; a1 += w1[i] * xv; a2 += w2[i] * xv; a3 += w3[i] * xv;         \
    } while (0)

D2D_INLINE void linear(const uint8_t *in, uint32_t in_n, const int8_t *w, const d2d_requant_t *rq,
                       uint32_t out_c, uint8_t *out, int core_id, int n_cores, int sgn)
{
    const int32_t K = (int32_t)in_n, shift = rq->shift, lo = rq->lo, hi = rq->hi;
    int32_t c, c_end;
    d2d_split((int32_t)out_c, core_id, n_cores, &c, &c_end);
    for (; c < c_end; c += 4) {
        /* leftovers repeat this core's last channel (same result, same byte) */
        const int32_t c1 = c + 1 < c_end ? c + 1 : c_end - 1;
        const int32_t c2 = c + 2 < c_end ? c + 2 : c_end - 1;
        const int32_t c3 = c + 3 < c_end ? c + 3 : c_end - 1;
        const int8_t *w0 = w + c * K, *w1 = w + c1 * K, *w2 = w + c2 * K, *w3 = w + c3 * K;
        const uint8_t *x = in;
        int32_t a0 = 0, a1 = 0, a2 = 0, a3 = 0, rest = K;
#ifdef D2D_USE_XPULP
        if ((((uintptr_t)x | (uintptr_t)w0 | (uintptr_t)w1 | (uintptr_t)w2 | (uintptr_t)w3) & 3u) == 0) {
            if (rest >= 4) {
                const int8_t *wp = w0;
                D2D_HWLOOP_DOT4X1(rest >> 2, sgn, x, wp, w1, w2, w3, a0, a1, a2, a3);
                w1 += wp - w0; w2 += wp - w0; w3 += wp - w0; w0 = wp;
                rest &= 3;
            }
        }
#endif
        for (const uint8_t *x_end = x + (rest & ~7); x != x_end;) {
            D2D_STEP_4X1(0); D2D_STEP_4X1(1); D2D_STEP_4X1(2); D2D_STEP_4X1(3);
            D2D_STEP_4X1(4); D2D_STEP_4X1(5); D2D_STEP_4X1(6); D2D_STEP_4X1(7);
            x += 8; w0 += 8; w1 += 8; w2 += 8; w3 += 8;
        }
        for (rest &= 7; rest > 0; rest--) {
            D2D_STEP_4X1(0);
            x++; w0++; w1++; w2++; w3++;
        }
        out[c] = (uint8_t)d2d_requant(a0, rq->kappa[c], rq->lambda[c], shift, lo, hi);
        out[c1] = (uint8_t)d2d_requant(a1, rq->kappa[c1], rq->lambda[c1], shift, lo, hi);
        out[c2] = (uint8_t)d2d_requant(a2, rq->kappa[c2], rq->lambda[c2], shift, lo, hi);
        out[c3] = (uint8_t)d2d_requant(a3, rq->kappa[c3], rq->lambda[c3], shift, lo, hi);
    }
}

void d2d_linear_u8_s8(const uint8_t *in, uint32_t in_n, const int8_t *w, const d2d_requant_t *rq,
                      uint32_t out_c, void *out, int core_id, int n_cores)
{
    linear(in, in_n, w, rq, out_c, (uint8_t *)out, core_id, n_cores, 0);
}

void d2d_linear_s8_s8(const int8_t *in, uint32_t in_n, const int8_t *w, const d2d_requant_t *rq,
                      uint32_t out_c, void *out, int core_id, int n_cores)
{
    linear((const uint8_t *)in, in_n, w, rq, out_c, (uint8_t *)out, core_id, n_cores, 1);
}
