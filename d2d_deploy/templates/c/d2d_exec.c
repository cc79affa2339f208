/* d2d_exec.c -- the generic double-buffered tile loop and the kernel wrappers it forks.
 *
 * See d2d_exec.h. DMA job bookkeeping: every transfer takes the next struct of a ring of
 * D2D_DMA_MAX_OUTSTANDING jobs (the DMA's hardware counters, d2d_runtime.h); when the ring is
 * full the oldest job is waited for first, so the loop never has more transfers outstanding
 * than the engine has counters, whatever the tiling (a channel-sliced tile issues one copy per
 * row). Waiting early only costs overlap, never correctness. The ring is a local of
 * d2d_exec_layer: on GAP8 it lives on the cluster master's stack, in L1, as DORY and PULP-NN
 * keep their DMA commands. Loads for tile i form job set i % 2 (so tile i+1's prefetch never
 * waits on tile i's), stores store set i % 2; a set is a run of ring sequence numbers and is
 * waited for all together.
 * Why the transfers are issued after the bookkeeping, right before the fork, and started
 * (d2d_dma_kick, d2d_runtime.h) by the kernel on core 0: on GAP8 the cluster reaches L2
 * through one path (GVSoC gap8_revc: cluster_ico, 4 B/cycle) shared by the DMA and the
 * instruction cache refills, which a transfer books for its whole length as it starts, so an
 * icache miss or L2 load while a transfer runs waits for the rest of it (the gvsoc backend's
 * header). Reading the tables (L2) and running the loop's and the kernel's cold code before
 * the transfers start keeps that wait off every core's path. The kernels that do not kick (pool,
 * add, linear, decode) are kicked by their wrapper here.
 */
#include "d2d_exec.h"

#include <stddef.h>

typedef struct d2d_dma_ring {
    d2d_dma_job_t job[D2D_DMA_MAX_OUTSTANDING];
    uint32_t seq[D2D_DMA_MAX_OUTSTANDING]; /* sequence number of the job a busy slot holds */
    uint8_t busy[D2D_DMA_MAX_OUTSTANDING]; /* issued, not yet waited for */
    uint32_t next;                         /* sequence number of the next transfer */
} d2d_dma_ring_t;

/* The jobs of one set: sequence numbers first .. end-1 (some may have been waited already). */
typedef struct d2d_jobs {
    uint32_t first, end;
} d2d_jobs_t;

static void ring_wait(d2d_dma_ring_t *ring, uint32_t slot)
{
    d2d_dma_wait(&ring->job[slot]);
    ring->busy[slot] = 0;
}

/* The job struct for the next transfer of `set` (which must be the set filled last). */
static d2d_dma_job_t *job_take(d2d_dma_ring_t *ring, d2d_jobs_t *set)
{
    uint32_t slot = ring->next % D2D_DMA_MAX_OUTSTANDING;
    if (ring->busy[slot])
        ring_wait(ring, slot); /* the oldest outstanding transfer */
    ring->busy[slot] = 1;
    ring->seq[slot] = ring->next++;
    set->end = ring->next;
    return &ring->job[slot];
}

static void set_begin(const d2d_dma_ring_t *ring, d2d_jobs_t *set)
{
    set->first = set->end = ring->next;
}

static void wait_all(d2d_dma_ring_t *ring, d2d_jobs_t *set)
{
    uint32_t s;
    for (s = set->first; s != set->end; s++) {
        uint32_t slot = s % D2D_DMA_MAX_OUTSTANDING;
        if (ring->busy[slot] && ring->seq[slot] == s)
            ring_wait(ring, slot);
    }
    set->first = set->end;
}

static void xfer_in(d2d_dma_ring_t *ring, d2d_jobs_t *set, uint8_t *l1, const uint8_t *l2, const d2d_xfer_t *x)
{
    uint32_t o;
    for (o = 0; o < x->n_outer; o++) {
        const uint8_t *src = l2 + o * x->outer_stride;
        uint8_t *dst = l1 + o * x->count * x->chunk;
        if (x->count == 1)
            d2d_dma_l2_to_l1_async(job_take(ring, set), dst, src, x->chunk);
        else
            d2d_dma_l2_to_l1_2d_async(job_take(ring, set), dst, src, x->count, x->chunk, x->stride);
    }
}

static void xfer_out(d2d_dma_ring_t *ring, d2d_jobs_t *set, uint8_t *l2, const uint8_t *l1, const d2d_xfer_t *x)
{
    uint32_t o;
    set_begin(ring, set);
    for (o = 0; o < x->n_outer; o++) {
        uint8_t *dst = l2 + o * x->outer_stride;
        const uint8_t *src = l1 + o * x->count * x->chunk;
        if (x->count == 1)
            d2d_dma_l1_to_l2_async(job_take(ring, set), dst, src, x->chunk);
        else
            d2d_dma_l1_to_l2_2d_async(job_take(ring, set), dst, src, x->count, x->chunk, x->stride);
    }
}

static int tile_padded(const d2d_tile_geom_t *g)
{
    return (g->pad_top | g->pad_left | g->pad_bottom | g->pad_right) != 0;
}

/* A padded tile's input lands in L1 in the padded layout d2d_zero_pad_hwc then completes: rows
 * of pitch (pad_left + in_w + pad_right) pixels from row pad_top (padded_row_bytes: its pitch,
 * 0 for a tile that does not land padded). Without left and right padding the rows land as they
 * come (the tile's own copy, pad_top rows in); with either, land_side_padded places them. */
static uint32_t padded_row_bytes(const d2d_layer_t *L, const d2d_tile_geom_t *g)
{
    if (!L->lands_padded || !tile_padded(g))
        return 0;
    return ((uint32_t)g->pad_left + g->in_w + g->pad_right) * g->in_c;
}

/* Each row of x (rows `stride` apart in L2) is read with the pad_left pixels before it and the
 * pad_right after it (the previous row's last pixels, the next one's first: one 2D load whose
 * rows overlap in L2), which land where the padding goes and are zeroed after. The tile's first
 * row (with left padding) and its last (with right padding) are loaded alone, exactly: the
 * pixels beyond them may lie outside the tensor. l1: the layout's row pad_top. */
#if defined(__GNUC__)
__attribute__((noinline)) /* once, out of the loop's path: the code reserve in L2 is tight */
#endif
static void land_side_padded(d2d_dma_ring_t *ring, d2d_jobs_t *set, uint8_t *l1, const uint8_t *l2,
                             const d2d_tile_geom_t *g, uint32_t pitch, uint32_t stride)
{
    const uint32_t left = (uint32_t)g->pad_left * g->in_c, row = (uint32_t)g->in_w * g->in_c;
    const uint32_t first = g->pad_left != 0, end = g->in_h - (g->pad_right != 0 && g->in_h > first);
    /* per load: its first row, rows, bytes a row, and the padding bytes it starts with */
    const uint32_t load[3][4] = {{0u, first, row, 0u}, {end, g->in_h - end, row, 0u}, {first, end - first, pitch, left}};
    uint32_t k;
    for (k = 0; k < 3; k++) {
        const d2d_xfer_t x = {1u, 0u, load[k][1], load[k][2], stride};
        if (x.count != 0)
            xfer_in(ring, set, l1 + load[k][0] * pitch + left - load[k][3], l2 + load[k][0] * stride - load[k][3], &x);
    }
}

static void issue_loads(d2d_dma_ring_t *ring, const d2d_layer_t *L, const d2d_tile_t *t, const d2d_tile_shape_t *s,
                        uint8_t *l1, uint8_t *const *tensors, d2d_jobs_t *set)
{
    uint32_t in_slot = D2D_TILE_IN_SLOT(t), w_slot = D2D_TILE_W_SLOT(t);
    set_begin(ring, set);
    if (D2D_TILE_LOAD_IN(t)) {
        const uint32_t pitch = padded_row_bytes(L, &s->g);
        uint8_t *x0 = l1 + L->l1.x0[in_slot] + s->g.pad_top * pitch;
        if (pitch != 0 && (s->g.pad_left | s->g.pad_right) != 0)
            land_side_padded(ring, set, x0, tensors[L->in_tensor[0]] + t->xin_off, &s->g, pitch, s->xin.stride);
        else
            xfer_in(ring, set, x0, tensors[L->in_tensor[0]] + t->xin_off, &s->xin);
        if (L->n_inputs == 2)
            xfer_in(ring, set, l1 + L->l1.x1[in_slot], tensors[L->in_tensor[1]] + t->xin_off, &s->xin);
    }
    if (D2D_TILE_LOAD_PARAMS(t)) {
        uint32_t n = s->g.out_c;
        if (L->weight != NULL)
            d2d_dma_l2_to_l1_async(job_take(ring, set), l1 + L->l1.w[w_slot],
                                   L->weight + (uint32_t)t->c0 * L->w_row, n * L->w_row);
        if (L->lut != NULL)
            d2d_dma_l2_to_l1_async(job_take(ring, set), l1 + L->l1.w[w_slot], L->lut, L->lut_bytes);
        if (L->kappa != NULL) {
            uint8_t *kl = l1 + L->l1.kl[w_slot];
            d2d_dma_l2_to_l1_async(job_take(ring, set), kl, L->kappa + t->c0, 4u * n);
            d2d_dma_l2_to_l1_async(job_take(ring, set), kl + 4u * n, L->lambda + t->c0, 4u * n);
        }
    }
}

static void call_setup(d2d_call_t *call, const d2d_layer_t *L, const d2d_tile_t *t, const d2d_tile_shape_t *s,
                       uint32_t out_slot, uint8_t *l1)
{
    uint32_t in_slot = D2D_TILE_IN_SLOT(t), w_slot = D2D_TILE_W_SLOT(t);
    const uint8_t *kl = l1 + L->l1.kl[w_slot];
    call->layer = L;
    call->g = &s->g;
    call->rq.kappa = (const int32_t *)(const void *)kl;
    call->rq.lambda = (const int32_t *)(const void *)(kl + 4u * s->g.out_c);
    call->rq.shift = L->shift;
    call->rq.lo = L->lo;
    call->rq.hi = L->hi;
    call->x0 = l1 + L->l1.x0[in_slot];
    call->x1 = l1 + L->l1.x1[in_slot];
    call->w = (const int8_t *)(const void *)(l1 + L->l1.w[w_slot]);
    call->lut = l1 + L->l1.w[w_slot];
    call->y = l1 + L->l1.y[out_slot];
    call->scratch = l1 + L->l1_scratch;
}

/* A tile as the loop uses it: its entry and its shape copied out of the layer's tables. */
typedef struct d2d_staged {
    d2d_tile_t t;
    d2d_tile_shape_t s;
} d2d_staged_t;

static void stage(d2d_staged_t *st, const d2d_layer_t *L, uint32_t i)
{
    st->t = L->tiles[i];
    st->s = L->shapes[D2D_TILE_SHAPE(&st->t)];
}

int d2d_exec_layer(const d2d_layer_t *L, uint8_t *const *tensors, d2d_layer_perf_t *perf)
{
    return d2d_exec_tiles(L, tensors, 0, L->n_tiles, perf);
}

int d2d_exec_tiles(const d2d_layer_t *L, uint8_t *const *tensors, uint32_t first, uint32_t end, d2d_layer_perf_t *perf)
{
    uint32_t i, t0, slot, leftover = 0;
    d2d_dma_ring_t ring;
    d2d_jobs_t load_jobs[2], store_jobs[2];
    d2d_call_t call;
    d2d_staged_t staged[2]; /* tile i in staged[i & 1] */
    d2d_xfer_t store_x = {0u, 0u, 0u, 0u, 0u}; /* double-buffered: tile i-1's output copy ... */
    uint32_t store_off = 0;                      /* ... and its L2 offset, started in iteration i */
    /* The descriptor, and each tile's entry and shape, are read from the tables (L2 on GAP8)
     * once, into locals (the master's stack, L1 on GAP8), and before the tile's transfers
     * start: on GAP8 a cluster core's L2 access queues behind the DMA's bursts on the same
     * path, and every core of the fork reads the geometry. */
    const d2d_layer_t layer = *L;
    uint8_t *out = tensors[layer.out_tensor];
    uint8_t *l1 = (uint8_t *)d2d_l1_alloc(layer.l1.total);
    L = &layer;
    if (l1 == NULL)
        return -1;
    ring.next = 0;
    for (slot = 0; slot < D2D_DMA_MAX_OUTSTANDING; slot++)
        ring.busy[slot] = 0;
    for (i = 0; i < 2; i++) {
        set_begin(&ring, &load_jobs[i]);
        set_begin(&ring, &store_jobs[i]);
    }
    stage(&staged[first & 1u], L, first);
    issue_loads(&ring, L, &staged[first & 1u].t, &staged[first & 1u].s, l1, tensors,
                &load_jobs[L->buffers == 2 ? (first & 1u) : 0u]);
    for (i = first; i < end; i++) {
        const d2d_staged_t *cur = &staged[i & 1u];
        d2d_staged_t *next = &staged[(i & 1u) ^ 1u];
        uint32_t set = L->buffers == 2 ? (i & 1u) : 0u;
        wait_all(&ring, &load_jobs[set]);
        wait_all(&ring, &store_jobs[set]); /* the store that last used this output slot */
        call_setup(&call, L, &cur->t, &cur->s, set, l1);
        if (L->buffers == 2) {
            /* double-buffered: the prefetch of tile i+1 and the store of tile i-1 start after
             * the bookkeeping, just before tile i's compute, and run while it computes */
            if (i + 1 < end) {
                stage(next, L, i + 1);
                issue_loads(&ring, L, &next->t, &next->s, l1, tensors, &load_jobs[set ^ 1u]);
            }
            if (i > first)
                xfer_out(&ring, &store_jobs[set ^ 1u], out + store_off, l1 + L->l1.y[set ^ 1u], &store_x);
            store_x = cur->s.xout;
            store_off = cur->t.xout_off;
        }
        t0 = d2d_perf_read();
        if (L->lands_padded && tile_padded(&cur->s.g)) /* its own fork: every core's zeroes before any reads them */
            d2d_team_fork(L->n_cores, d2d_call_zero_pad, &call);
        d2d_team_fork(L->n_cores, L->kernel, &call);
        perf->kernel += d2d_perf_read() - t0;
        d2d_dma_kick(); /* what the kernel did not start (a core 0 without work) */
        if (L->buffers == 1) {
            xfer_out(&ring, &store_jobs[0], out + cur->t.xout_off, l1 + L->l1.y[0], &cur->s.xout);
            if (i + 1 < end) {
                stage(next, L, i + 1);
                issue_loads(&ring, L, &next->t, &next->s, l1, tensors, &load_jobs[0]);
            }
        }
    }
    if (L->buffers == 2) /* the last tile's store */
        xfer_out(&ring, &store_jobs[(end - 1u) & 1u], out + store_off, l1 + L->l1.y[(end - 1u) & 1u], &store_x);
    wait_all(&ring, &store_jobs[0]);
    wait_all(&ring, &store_jobs[1]);
    /* Every job has been waited for by now; one that was not (a loop bug) would hold a DMA
     * counter past the layer: wait for it, loudly, so the next layer starts clean. */
    for (slot = 0; slot < D2D_DMA_MAX_OUTSTANDING; slot++) {
        if (ring.busy[slot]) {
            ring_wait(&ring, slot);
            leftover++;
        }
    }
    if (leftover != 0)
        d2d_print("d2d_exec_layer %s: %lu DMA job(s) were never waited for\n", L->name, (unsigned long)leftover);
    d2d_l1_free(l1, L->l1.total);
    return 0;
}

/* ---- kernel wrappers: one per variant, each core calls the kernel with its id ---------- */

#define D2D_CALL_CONV(name, kernel, intype)                                                      \
    void name(void *arg)                                                                         \
    {                                                                                            \
        const d2d_call_t *c = (const d2d_call_t *)arg;                                           \
        kernel(c->g, (const intype *)c->x0, c->w, &c->rq, c->y, d2d_core_id(), d2d_n_cores());    \
    }

D2D_CALL_CONV(d2d_call_conv2d_u8_s8, d2d_conv2d_u8_s8, uint8_t)
D2D_CALL_CONV(d2d_call_conv2d_s8_s8, d2d_conv2d_s8_s8, int8_t)
D2D_CALL_CONV(d2d_call_conv1x1_u8_s8, d2d_conv1x1_u8_s8, uint8_t)
D2D_CALL_CONV(d2d_call_conv1x1_s8_s8, d2d_conv1x1_s8_s8, int8_t)
D2D_CALL_CONV(d2d_call_conv2d_c1_u8_s8, d2d_conv2d_c1_u8_s8, uint8_t)
D2D_CALL_CONV(d2d_call_conv2d_c1_s8_s8, d2d_conv2d_c1_s8_s8, int8_t)
D2D_CALL_CONV(d2d_call_dwconv2d_u8_s8, d2d_dwconv2d_u8_s8, uint8_t)
D2D_CALL_CONV(d2d_call_dwconv2d_s8_s8, d2d_dwconv2d_s8_s8, int8_t)

void d2d_call_zero_pad(void *arg)
{
    const d2d_call_t *c = (const d2d_call_t *)arg;
    d2d_zero_pad_hwc(c->g, (uint8_t *)(uintptr_t)c->x0, d2d_core_id(), d2d_n_cores());
}

/* The geometry a padded conv's kernel reads its input with: on a tile with padding that of
 * the padded input d2d_call_zero_pad completed (the same windows, none of them clipped; *buf holds it). */
#if defined(__GNUC__)
__attribute__((noinline)) /* one copy for both wrappers: the code reserve in L2 is tight */
#endif
static const d2d_tile_geom_t *padded_input(const d2d_call_t *c, d2d_tile_geom_t *buf)
{
    const d2d_tile_geom_t *g = c->g;
    if (!tile_padded(g))
        return g;
    *buf = *g;
    buf->in_h = (uint16_t)(g->in_h + g->pad_top + g->pad_bottom);
    buf->in_w = (uint16_t)(g->in_w + g->pad_left + g->pad_right);
    buf->pad_top = buf->pad_left = buf->pad_bottom = buf->pad_right = 0;
    return buf;
}

#define D2D_CALL_PADDED_CONV(name, kernel, intype)                                               \
    void name(void *arg)                                                                         \
    {                                                                                            \
        const d2d_call_t *c = (const d2d_call_t *)arg;                                           \
        d2d_tile_geom_t buf;                                                                     \
        const d2d_tile_geom_t *g = padded_input(c, &buf);                                        \
        kernel(g, (const intype *)c->x0, c->w, &c->rq, c->y, d2d_core_id(), d2d_n_cores());      \
    }

D2D_CALL_PADDED_CONV(d2d_call_padded_conv2d_u8_s8, d2d_conv2d_u8_s8, uint8_t)
D2D_CALL_PADDED_CONV(d2d_call_padded_conv2d_s8_s8, d2d_conv2d_s8_s8, int8_t)

/* For the wrappers of kernels that do not start the tile's transfers themselves. */
static void kick_on_master(void)
{
    if (d2d_core_id() == 0)
        d2d_dma_kick();
}

void d2d_call_maxpool_u8(void *arg)
{
    const d2d_call_t *c = (const d2d_call_t *)arg;
    kick_on_master();
    d2d_maxpool_u8(c->g, (const uint8_t *)c->x0, (uint8_t *)c->y, d2d_core_id(), d2d_n_cores());
}

void d2d_call_maxpool_s8(void *arg)
{
    const d2d_call_t *c = (const d2d_call_t *)arg;
    kick_on_master();
    d2d_maxpool_s8(c->g, (const int8_t *)c->x0, (int8_t *)c->y, d2d_core_id(), d2d_n_cores());
}

void d2d_call_avgpool_u8(void *arg)
{
    const d2d_call_t *c = (const d2d_call_t *)arg;
    kick_on_master();
    d2d_avgpool_u8(c->g, (const uint8_t *)c->x0, &c->rq, c->y, d2d_core_id(), d2d_n_cores());
}

void d2d_call_avgpool_s8(void *arg)
{
    const d2d_call_t *c = (const d2d_call_t *)arg;
    kick_on_master();
    d2d_avgpool_s8(c->g, (const int8_t *)c->x0, &c->rq, c->y, d2d_core_id(), d2d_n_cores());
}

#define D2D_CALL_ADD(name, kernel, t0, t1)                                                       \
    void name(void *arg)                                                                         \
    {                                                                                            \
        const d2d_call_t *c = (const d2d_call_t *)arg;                                           \
        const d2d_tile_geom_t *g = c->g;                                                  \
        kick_on_master();                                                                        \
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
    kick_on_master();
    const d2d_tile_geom_t *g = c->g;
    d2d_linear_u8_s8((const uint8_t *)c->x0, (uint32_t)g->in_h * g->in_w * g->in_c, c->w, &c->rq, g->out_c, c->y,
                     d2d_core_id(), d2d_n_cores());
}

void d2d_call_linear_s8_s8(void *arg)
{
    const d2d_call_t *c = (const d2d_call_t *)arg;
    kick_on_master();
    const d2d_tile_geom_t *g = c->g;
    d2d_linear_s8_s8((const int8_t *)c->x0, (uint32_t)g->in_h * g->in_w * g->in_c, c->w, &c->rq, g->out_c, c->y,
                     d2d_core_id(), d2d_n_cores());
}

/* decode: every core sums its share of the cells into the L1 scratch, the last one combines
 * (d2d_kernels.h); the sums are int64, the scratch 4-byte aligned: rounded up to 8 bytes here
 * (kernel_select.py budgets the 4 bytes this may take). */
void d2d_call_decode_s8(void *arg)
{
    const d2d_call_t *c = (const d2d_call_t *)arg;
    kick_on_master();
    const d2d_tile_geom_t *g = c->g;
    d2d_decode_sums_t *sums = (d2d_decode_sums_t *)(void *)(((uintptr_t)c->scratch + 7u) & ~(uintptr_t)7u);
    d2d_decode_s8((const int8_t *)c->x0, g->in_h, g->in_w, c->lut, c->layer->d_max_mm, c->layer->cell_px, sums,
                  (int32_t *)c->y, d2d_core_id(), d2d_n_cores());
}
