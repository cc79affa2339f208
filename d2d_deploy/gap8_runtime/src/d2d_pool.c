/* d2d_pool.c -- max and average pooling over one HWC tile (ir.py maxpool / avgpool), split over
 * output pixels. Padding is bounds-checked: it never wins a max and adds zero to a sum (the
 * average's divisor, padding included, is folded into kappa by the quantizer). */
#include "d2d_kernels_internal.h"

/* Valid window range [*i0, *i1) x [*j0, *j1) of output pixel (oh, ow); origin (*r0, *q0). */
D2D_INLINE void pool_window(const d2d_tile_geom_t *g, int32_t oh, int32_t ow, int32_t *r0, int32_t *q0,
                            int32_t *i0, int32_t *i1, int32_t *j0, int32_t *j1)
{
    *r0 = oh * g->sh - g->pad_top;
    *q0 = ow * g->sw - g->pad_left;
    *i0 = *r0 < 0 ? -*r0 : 0;
    *i1 = (int32_t)g->in_h - *r0 < g->kh ? (int32_t)g->in_h - *r0 : g->kh;
    *j0 = *q0 < 0 ? -*q0 : 0;
    *j1 = (int32_t)g->in_w - *q0 < g->kw ? (int32_t)g->in_w - *q0 : g->kw;
}

D2D_INLINE void maxpool(const d2d_tile_geom_t *g, const uint8_t *in, uint8_t *out, int core_id,
                        int n_cores, int sgn)
{
    const int32_t C = g->in_c, in_w = g->in_w, out_w = g->out_w;
    int32_t p, p_end;
    d2d_split((int32_t)g->out_h * out_w, core_id, n_cores, &p, &p_end);
    for (; p < p_end; p++) {
        int32_t r0, q0, i0, i1, j0, j1;
        pool_window(g, p / out_w, p % out_w, &r0, &q0, &i0, &i1, &j0, &j1);
        for (int32_t c = 0; c < C; c++) {
            int32_t m = sgn ? -128 : 0; /* the type minimum: what padding is worth */
            for (int32_t i = i0; i < i1; i++)
                for (int32_t j = j0; j < j1; j++) {
                    const int32_t v = d2d_ld(in, ((r0 + i) * in_w + q0 + j) * C + c, sgn);
                    m = v > m ? v : m;
                }
            out[p * C + c] = (uint8_t)m;
        }
    }
}

D2D_INLINE void avgpool(const d2d_tile_geom_t *g, const uint8_t *in, const d2d_requant_t *rq,
                        uint8_t *out, int core_id, int n_cores, int sgn)
{
    const int32_t C = g->in_c, in_w = g->in_w, out_w = g->out_w;
    int32_t p, p_end;
    d2d_split((int32_t)g->out_h * out_w, core_id, n_cores, &p, &p_end);
    for (; p < p_end; p++) {
        int32_t r0, q0, i0, i1, j0, j1;
        pool_window(g, p / out_w, p % out_w, &r0, &q0, &i0, &i1, &j0, &j1);
        for (int32_t c = 0; c < C; c++) {
            int32_t acc = 0;
            for (int32_t i = i0; i < i1; i++)
                for (int32_t j = j0; j < j1; j++)
                    acc += d2d_ld(in, ((r0 + i) * in_w + q0 + j) * C + c, sgn);
            out[p * C + c] =
                (uint8_t)d2d_requant(acc, rq->kappa[c], rq->lambda[c], rq->shift, rq->lo, rq->hi);
        }
    }
}

void d2d_maxpool_u8(const d2d_tile_geom_t *g, const uint8_t *in, uint8_t *out, int core_id, int n_cores)
{
    maxpool(g, in, out, core_id, n_cores, 0);
}

void d2d_maxpool_s8(const d2d_tile_geom_t *g, const int8_t *in, int8_t *out, int core_id, int n_cores)
{
    maxpool(g, (const uint8_t *)in, (uint8_t *)out, core_id, n_cores, 1);
}

void d2d_avgpool_u8(const d2d_tile_geom_t *g, const uint8_t *in, const d2d_requant_t *rq,
                    void *out, int core_id, int n_cores)
{
    avgpool(g, in, rq, (uint8_t *)out, core_id, n_cores, 0);
}

void d2d_avgpool_s8(const d2d_tile_geom_t *g, const int8_t *in, const d2d_requant_t *rq,
                    void *out, int core_id, int n_cores)
{
    avgpool(g, (const uint8_t *)in, rq, (uint8_t *)out, core_id, n_cores, 1);
}
