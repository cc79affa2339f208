/* d2d_add.c -- residual add of two same-shape tiles (ir.py add), elementwise over contiguous
 * per-core ranges; one variant per pair of input types. */
#include "d2d_kernels_internal.h"

D2D_INLINE void add(const uint8_t *x0, const uint8_t *x1, uint8_t *out, uint32_t n,
                    const d2d_add_params_t *p, int core_id, int n_cores, int sgn0, int sgn1)
{
    const int32_t k0 = p->kappa0, k1 = p->kappa1, lambda = p->lambda, shift = p->shift;
    const int32_t lo = p->lo, hi = p->hi;
    int32_t i, end;
    d2d_split((int32_t)n, core_id, n_cores, &i, &end);
    for (; i < end; i++)
        out[i] = (uint8_t)d2d_clamp((k0 * d2d_ld(x0, i, sgn0) + k1 * d2d_ld(x1, i, sgn1) + lambda) >> shift,
                                    lo, hi);
}

void d2d_add_u8_u8(const uint8_t *x0, const uint8_t *x1, void *out, uint32_t n,
                   const d2d_add_params_t *p, int core_id, int n_cores)
{
    add(x0, x1, (uint8_t *)out, n, p, core_id, n_cores, 0, 0);
}

void d2d_add_u8_s8(const uint8_t *x0, const int8_t *x1, void *out, uint32_t n,
                   const d2d_add_params_t *p, int core_id, int n_cores)
{
    add(x0, (const uint8_t *)x1, (uint8_t *)out, n, p, core_id, n_cores, 0, 1);
}

void d2d_add_s8_u8(const int8_t *x0, const uint8_t *x1, void *out, uint32_t n,
                   const d2d_add_params_t *p, int core_id, int n_cores)
{
    add((const uint8_t *)x0, x1, (uint8_t *)out, n, p, core_id, n_cores, 1, 0);
}

void d2d_add_s8_s8(const int8_t *x0, const int8_t *x1, void *out, uint32_t n,
                   const d2d_add_params_t *p, int core_id, int n_cores)
{
    add((const uint8_t *)x0, (const uint8_t *)x1, (uint8_t *)out, n, p, core_id, n_cores, 1, 1);
}
