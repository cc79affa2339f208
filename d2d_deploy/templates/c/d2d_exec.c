/* d2d_exec.c -- the generic double-buffered tile loop and the kernel wrappers it forks.
 *
 * See d2d_exec.h. Job bookkeeping: loads for tile i go to job set i % 2 (so tile i+1's
 * prefetch never waits on tile i's), stores to store set i % 2; a set's jobs are waited for
 * all together. D2D_MAX_XFER_ROWS (d2d_config.h, from the plan) bounds the 2D copies of one
 * transfer.
 */
#include "d2d_exec.h"

#include <stddef.h>

#include "d2d_config.h"

#define D2D_LOAD_JOBS (2 * D2D_MAX_XFER_ROWS + 3)

typedef struct d2d_jobs {
    d2d_dma_job_t job[D2D_LOAD_JOBS];
    uint32_t n;
} d2d_jobs_t;

static d2d_jobs_t load_jobs[2], store_jobs[2];

static void wait_all(d2d_jobs_t *set)
{
    uint32_t k;
    for (k = 0; k < set->n; k++)
        d2d_dma_wait(&set->job[k]);
    set->n = 0;
}

static void xfer_in(d2d_jobs_t *set, uint8_t *l1, const uint8_t *l2, const d2d_xfer_t *x)
{
    uint32_t o;
    for (o = 0; o < x->n_outer; o++) {
        const uint8_t *src = l2 + x->l2_off + o * x->outer_stride;
        uint8_t *dst = l1 + o * x->count * x->chunk;
        if (x->count == 1)
            d2d_dma_l2_to_l1_async(&set->job[set->n++], dst, src, x->chunk);
        else
            d2d_dma_l2_to_l1_2d_async(&set->job[set->n++], dst, src, x->count, x->chunk, x->stride);
    }
}

static void xfer_out(d2d_jobs_t *set, uint8_t *l2, const uint8_t *l1, const d2d_xfer_t *x)
{
    uint32_t o;
    for (o = 0; o < x->n_outer; o++) {
        uint8_t *dst = l2 + x->l2_off + o * x->outer_stride;
        const uint8_t *src = l1 + o * x->count * x->chunk;
        if (x->count == 1)
            d2d_dma_l1_to_l2_async(&set->job[set->n++], dst, src, x->chunk);
        else
            d2d_dma_l1_to_l2_2d_async(&set->job[set->n++], dst, src, x->count, x->chunk, x->stride);
    }
}

static void issue_loads(const d2d_layer_t *L, const d2d_tile_t *t, uint8_t *l1, uint8_t *const *tensors,
                        d2d_jobs_t *set)
{
    if (t->load_in) {
        xfer_in(set, l1 + L->l1.x0[t->in_slot], tensors[L->in_tensor[0]], &t->xin);
        if (L->n_inputs == 2)
            xfer_in(set, l1 + L->l1.x1[t->in_slot], tensors[L->in_tensor[1]], &t->xin);
    }
    if (t->load_params) {
        uint32_t n = t->g.out_c;
        if (L->weight != NULL)
            d2d_dma_l2_to_l1_async(&set->job[set->n++], l1 + L->l1.w[t->w_slot],
                                   L->weight + (uint32_t)t->c0 * L->w_row, n * L->w_row);
        if (L->lut != NULL)
            d2d_dma_l2_to_l1_async(&set->job[set->n++], l1 + L->l1.w[t->w_slot], L->lut, L->lut_bytes);
        if (L->kappa != NULL) {
            uint8_t *kl = l1 + L->l1.kl[t->w_slot];
            d2d_dma_l2_to_l1_async(&set->job[set->n++], kl, L->kappa + t->c0, 4u * n);
            d2d_dma_l2_to_l1_async(&set->job[set->n++], kl + 4u * n, L->lambda + t->c0, 4u * n);
        }
    }
}

static void compute(const d2d_layer_t *L, const d2d_tile_t *t, uint8_t *l1)
{
    d2d_call_t call;
    const uint8_t *kl = l1 + L->l1.kl[t->w_slot];
    call.layer = L;
    call.tile = t;
    call.rq.kappa = (const int32_t *)(const void *)kl;
    call.rq.lambda = (const int32_t *)(const void *)(kl + 4u * t->g.out_c);
    call.rq.shift = L->shift;
    call.rq.lo = L->lo;
    call.rq.hi = L->hi;
    call.x0 = l1 + L->l1.x0[t->in_slot];
    call.x1 = l1 + L->l1.x1[t->in_slot];
    call.w = (const int8_t *)(const void *)(l1 + L->l1.w[t->w_slot]);
    call.lut = l1 + L->l1.w[t->w_slot];
    call.y = l1 + L->l1.y[t->out_slot];
    d2d_team_fork(L->n_cores, L->kernel, &call);
}

int d2d_exec_layer(const d2d_layer_t *L, uint8_t *const *tensors, d2d_layer_perf_t *perf)
{
    uint32_t i, t0;
    uint8_t *out = tensors[L->out_tensor];
    uint8_t *l1 = (uint8_t *)d2d_l1_alloc(L->l1.total);
    if (l1 == NULL)
        return -1;
    issue_loads(L, &L->tiles[0], l1, tensors, &load_jobs[0]);
    for (i = 0; i < L->n_tiles; i++) {
        const d2d_tile_t *t = &L->tiles[i];
        uint32_t set = L->buffers == 2 ? (i & 1u) : 0u;
        if (L->buffers == 2 && i + 1 < L->n_tiles)
            issue_loads(L, &L->tiles[i + 1], l1, tensors, &load_jobs[set ^ 1u]);
        wait_all(&load_jobs[set]);
        wait_all(&store_jobs[set]); /* the store that last used this output slot */
        t0 = d2d_perf_read();
        compute(L, t, l1);
        perf->kernel += d2d_perf_read() - t0;
        xfer_out(&store_jobs[set], out, l1 + L->l1.y[t->out_slot], &t->xout);
        if (L->buffers == 1 && i + 1 < L->n_tiles) {
            issue_loads(L, &L->tiles[i + 1], l1, tensors, &load_jobs[0]);
        }
    }
    wait_all(&store_jobs[0]);
    wait_all(&store_jobs[1]);
    d2d_l1_free(l1, L->l1.total);
    return 0;
}

/* ---- kernel wrappers: one per variant, each core calls the kernel with its id ---------- */

#define D2D_CALL_CONV(name, kernel, intype)                                                      \
    void name(void *arg)                                                                         \
    {                                                                                            \
        const d2d_call_t *c = (const d2d_call_t *)arg;                                           \
        kernel(&c->tile->g, (const intype *)c->x0, c->w, &c->rq, c->y, d2d_core_id(), d2d_n_cores());    \
    }

D2D_CALL_CONV(d2d_call_conv2d_u8_s8, d2d_conv2d_u8_s8, uint8_t)
D2D_CALL_CONV(d2d_call_conv2d_s8_s8, d2d_conv2d_s8_s8, int8_t)
D2D_CALL_CONV(d2d_call_conv1x1_u8_s8, d2d_conv1x1_u8_s8, uint8_t)
D2D_CALL_CONV(d2d_call_conv1x1_s8_s8, d2d_conv1x1_s8_s8, int8_t)
D2D_CALL_CONV(d2d_call_conv2d_c1_u8_s8, d2d_conv2d_c1_u8_s8, uint8_t)
D2D_CALL_CONV(d2d_call_conv2d_c1_s8_s8, d2d_conv2d_c1_s8_s8, int8_t)
D2D_CALL_CONV(d2d_call_dwconv2d_u8_s8, d2d_dwconv2d_u8_s8, uint8_t)
D2D_CALL_CONV(d2d_call_dwconv2d_s8_s8, d2d_dwconv2d_s8_s8, int8_t)

void d2d_call_maxpool_u8(void *arg)
{
    const d2d_call_t *c = (const d2d_call_t *)arg;
    d2d_maxpool_u8(&c->tile->g, (const uint8_t *)c->x0, (uint8_t *)c->y, d2d_core_id(), d2d_n_cores());
}

void d2d_call_maxpool_s8(void *arg)
{
    const d2d_call_t *c = (const d2d_call_t *)arg;
    d2d_maxpool_s8(&c->tile->g, (const int8_t *)c->x0, (int8_t *)c->y, d2d_core_id(), d2d_n_cores());
}

void d2d_call_avgpool_u8(void *arg)
{
    const d2d_call_t *c = (const d2d_call_t *)arg;
    d2d_avgpool_u8(&c->tile->g, (const uint8_t *)c->x0, &c->rq, c->y, d2d_core_id(), d2d_n_cores());
}

void d2d_call_avgpool_s8(void *arg)
{
    const d2d_call_t *c = (const d2d_call_t *)arg;
    d2d_avgpool_s8(&c->tile->g, (const int8_t *)c->x0, &c->rq, c->y, d2d_core_id(), d2d_n_cores());
}

#define D2D_CALL_ADD(name, kernel, t0, t1)                                                       \
    void name(void *arg)                                                                         \
    {                                                                                            \
        const d2d_call_t *c = (const d2d_call_t *)arg;                                           \
        const d2d_tile_geom_t *g = &c->tile->g;                                                  \
        kernel((const t0 *)c->x0, (const t1 *)c->x1, c->y, (uint32_t)g->out_h * g->out_w * g->out_c, \
               &c->layer->add, d2d_core_id(), d2d_n_cores());                                    \
    }

D2D_CALL_ADD(d2d_call_add_u8_u8, d2d_add_u8_u8, uint8_t, uint8_t)
D2D_CALL_ADD(d2d_call_add_u8_s8, d2d_add_u8_s8, uint8_t, int8_t)
D2D_CALL_ADD(d2d_call_add_s8_u8, d2d_add_s8_u8, int8_t, uint8_t)
D2D_CALL_ADD(d2d_call_add_s8_s8, d2d_add_s8_s8, int8_t, int8_t)

void d2d_call_linear_u8_s8(void *arg)
{
    const d2d_call_t *c = (const d2d_call_t *)arg;
    const d2d_tile_geom_t *g = &c->tile->g;
    d2d_linear_u8_s8((const uint8_t *)c->x0, (uint32_t)g->in_h * g->in_w * g->in_c, c->w, &c->rq, g->out_c, c->y,
                     d2d_core_id(), d2d_n_cores());
}

void d2d_call_linear_s8_s8(void *arg)
{
    const d2d_call_t *c = (const d2d_call_t *)arg;
    const d2d_tile_geom_t *g = &c->tile->g;
    d2d_linear_s8_s8((const int8_t *)c->x0, (uint32_t)g->in_h * g->in_w * g->in_c, c->w, &c->rq, g->out_c, c->y,
                     d2d_core_id(), d2d_n_cores());
}

/* decode runs on one core (the layer is forked with n_cores = 1). */
void d2d_call_decode_s8(void *arg)
{
    const d2d_call_t *c = (const d2d_call_t *)arg;
    const d2d_tile_geom_t *g = &c->tile->g;
    d2d_decode_s8((const int8_t *)c->x0, g->in_h, g->in_w, c->lut, c->layer->d_max_mm, c->layer->cell_px,
                  (int32_t *)c->y);
}
