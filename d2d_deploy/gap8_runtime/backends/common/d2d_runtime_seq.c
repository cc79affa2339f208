/* d2d_runtime_seq.c -- the runtime of the two sequential emulation backends (host, rv32):
 * one core emulates the cluster. A team fork runs every core id in turn; L1 is one heap
 * block of exactly the size asked for, carved by a LIFO bump allocator. The counter itself
 * (d2d_perf_read) comes from the backend's own file.
 *
 * DMA behaves like an engine running beside the core, at its most adversarial: issuing a
 * job fills its destination with a poison byte (a new one per job) and copies nothing; the
 * copy (reading the source as it is then) happens when the job completes, which is at its
 * d2d_dma_wait -- or, with D2D_DMA_RANDOM_SEED set, possibly earlier: every DMA call then
 * completes a random outstanding job with probability 1/2 first, so jobs finish in random
 * order. A program that reads a destination before its wait, forgets a wait, or overwrites a
 * source before the wait gets poison or late data and fails verification at that layer. Two
 * transfers in flight at once whose L1 sides overlap, one of them writing L1 (a prefetch into
 * a buffer that is still being filled or stored from), are an error whatever the completion
 * order. The counter spent in the DMA calls (poisoning and copies) is accumulated for
 * d2d_perf_dma.
 *
 * L3 (d2d_l3_*) is one more heap block, of exactly the L3 bytes the plan uses, filled with the
 * program's L3 image at d2d_l3_init; its transfers follow the same rules as the DMA's: poison
 * at issue, copy at the wait (or, in random mode, earlier), overlapping in-flight transfers
 * and job reuse refused. Their counter is accumulated for d2d_perf_dma too.
 *
 * Misuse that GAP8 would turn into silent corruption or a hang (a wait on a job never
 * issued, a transfer over the DMA's 16-bit size, more than D2D_DMA_MAX_OUTSTANDING jobs
 * outstanding, a fork inside a fork, L1 exhausted) prints one line naming the call and the
 * numbers, then aborts.
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "d2d_runtime.h"

#if defined(__SANITIZE_ADDRESS__)
#include <sanitizer/asan_interface.h>
#define D2D_POISON(p, n) ASAN_POISON_MEMORY_REGION((p), (n))
#define D2D_UNPOISON(p, n) ASAN_UNPOISON_MEMORY_REGION((p), (n))
#else
#define D2D_POISON(p, n) ((void)(p), (void)(n))
#define D2D_UNPOISON(p, n) ((void)(p), (void)(n))
#endif

/* job states: a 32-bit marker, so an uninitialised job is very unlikely to look issued */
#define D2D_JOB_ISSUED 0x6a0b15edu /* destination poisoned, copy pending */
#define D2D_JOB_DONE 0x0d0e0d0eu   /* copied (random mode: maybe before its wait), wait pending */
#define D2D_JOB_WAITED 0x3a17ed00u /* waited for: the struct may be reused */

static uint8_t *l1_base;
static uint32_t l1_size, l1_used;
static int team_core_id = 0, team_n_cores = 1, in_fork = 0;
static uint32_t dma_counter_total;

static void d2d_fail(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    fputs("d2d runtime error: ", stderr);
    vfprintf(stderr, fmt, ap);
    fputc('\n', stderr);
    va_end(ap);
    abort();
}

/* Jobs issued and not yet waited for, in issue order, complete or not: a DMA job holds one of
 * the DMA's counters until its wait (as on GAP8); L3 jobs are listed the same way. */
typedef struct {
    void **job;
    uint32_t n;
} inflight_t;

#define D2D_L3_MAX_OUTSTANDING 16u /* in-flight L3 transfers checked against each other */

static void *dma_jobs[D2D_DMA_MAX_OUTSTANDING], *l3_jobs[D2D_L3_MAX_OUTSTANDING];
static inflight_t dma_inflight = {dma_jobs, 0};
static inflight_t l3_inflight = {l3_jobs, 0};
static uint32_t poison_state = 0x2545f491u, random_state; /* random_state 0: completion at wait only */

static uint32_t xorshift(uint32_t *s)
{
    *s ^= *s << 13;
    *s ^= *s >> 17;
    *s ^= *s << 5;
    return *s;
}

static void dma_random_init(void)
{
    const char *env = NULL;
    uint32_t seed = 0;
#ifdef D2D_DMA_RANDOM_SEED
    seed = (uint32_t)(D2D_DMA_RANDOM_SEED);
#endif
#ifdef D2D_BACKEND_HOST
    env = getenv("D2D_DMA_RANDOM_SEED");
#endif
    if (env != NULL && *env != '\0')
        seed = (uint32_t)strtoul(env, NULL, 0);
    random_state = seed;
    if (seed)
        d2d_print("d2d runtime: DMA jobs complete in random order (seed %lu)\n", (unsigned long)seed);
}

static uint32_t inflight_index(const inflight_t *l, const void *job)
{
    uint32_t k;
    for (k = 0; k < l->n && l->job[k] != job; k++)
        ;
    return k; /* l->n: not in flight */
}

static void inflight_remove(inflight_t *l, uint32_t k)
{
    for (; k + 1 < l->n; k++)
        l->job[k] = l->job[k + 1];
    l->n--;
}

/* Random mode: half the time one in-flight job, picked at random, to complete now; else NULL. */
static void *inflight_pick(const inflight_t *l)
{
    if (random_state != 0 && l->n > 0 && (xorshift(&random_state) & 1u))
        return l->job[xorshift(&random_state) % l->n];
    return NULL;
}

/* The transfer itself: the source is read now, as the engine would at completion. */
static void dma_complete(d2d_dma_job_t *job)
{
    for (uint32_t r = 0; r < job->count; r++)
        memcpy(job->dst + (size_t)r * job->dst_stride, job->src + (size_t)r * job->src_stride, job->chunk);
    job->state = D2D_JOB_DONE;
}

void d2d_runtime_init(void)
{
    dma_counter_total = 0;
    dma_random_init();
}

int d2d_l1_init(uint32_t bytes)
{
    if (l1_base != NULL)
        d2d_fail("d2d_l1_init(%lu): L1 already initialised", (unsigned long)bytes);
    /* exactly `bytes`, so ASan reports the first byte past the plan's L1 */
    l1_base = (uint8_t *)malloc(bytes ? bytes : 1u);
    if (l1_base == NULL)
        return -1;
    l1_size = bytes;
    l1_used = 0;
    D2D_POISON(l1_base, bytes);
    return 0;
}

void *d2d_l1_alloc(uint32_t bytes)
{
    uint32_t take = D2D_ALIGN4(bytes);
    uint8_t *p;
    if (l1_base == NULL || take > l1_size - l1_used) {
        d2d_print("d2d_l1_alloc(%lu): L1 exhausted (%lu of %lu bytes used)\n", (unsigned long)bytes,
                  (unsigned long)l1_used, (unsigned long)l1_size);
        return NULL;
    }
    p = l1_base + l1_used;
    l1_used += take;
    D2D_UNPOISON(p, bytes);
    return p;
}

void d2d_l1_free(void *p, uint32_t bytes)
{
    uint32_t take = D2D_ALIGN4(bytes);
    if (take > l1_used || (uint8_t *)p != l1_base + (l1_used - take))
        d2d_fail("d2d_l1_free(%p, %lu): not the most recent L1 allocation", p, (unsigned long)bytes);
    l1_used -= take;
    D2D_POISON(p, take);
}

void d2d_l1_deinit(void)
{
    if (l1_base != NULL) {
        D2D_UNPOISON(l1_base, l1_size);
        free(l1_base);
    }
    l1_base = NULL;
    l1_size = l1_used = 0;
}

/* Random mode: maybe complete one outstanding job now, ahead of its wait. */
static void dma_maybe_complete_one(void)
{
    d2d_dma_job_t *job = (d2d_dma_job_t *)inflight_pick(&dma_inflight);
    if (job != NULL && job->state == D2D_JOB_ISSUED)
        dma_complete(job);
}

/* Start `count` rows of `chunk` bytes: poison the destination, record the copy for later. */
static void dma_issue(d2d_dma_job_t *job, uint8_t *dst, const uint8_t *src, uint32_t count, uint32_t chunk,
                      uint32_t dst_stride, uint32_t src_stride, uint32_t to_l1, const char *what)
{
    const uint8_t *l1 = to_l1 ? dst : src;
    uint8_t poison;
    uint32_t t0 = d2d_perf_read();
    if (count == 0 || chunk == 0 || (uint64_t)count * chunk > D2D_DMA_MAX_BYTES)
        d2d_fail("%s: %lu x %lu bytes is outside 1..%u bytes", what, (unsigned long)count,
                 (unsigned long)chunk, D2D_DMA_MAX_BYTES);
    if (inflight_index(&dma_inflight, job) < dma_inflight.n)
        d2d_fail("%s: job %p reused before its wait", what, (void *)job);
    dma_maybe_complete_one();
    if (dma_inflight.n == D2D_DMA_MAX_OUTSTANDING)
        d2d_fail("%s: a transfer beyond the %u outstanding ones the DMA has counters for (GAP8 would "
                 "stall the issuing core forever); wait for one first", what, (unsigned)D2D_DMA_MAX_OUTSTANDING);
    for (uint32_t k = 0; k < dma_inflight.n; k++) {
        const d2d_dma_job_t *o = (const d2d_dma_job_t *)dma_inflight.job[k];
        const uint8_t *o_l1 = o->to_l1 ? o->dst : o->src;
        if ((to_l1 || o->to_l1) && l1 < o_l1 + (size_t)o->count * o->chunk && o_l1 < l1 + (size_t)count * chunk)
            d2d_fail("%s: its L1 bytes overlap those of a transfer still outstanding (%s L1), one of them "
                     "writing L1: wait for that one first", what, o->to_l1 ? "into" : "from");
    }
    poison = (uint8_t)(xorshift(&poison_state) >> 24); /* a fresh byte per job, so poisons differ */
    for (uint32_t r = 0; r < count; r++)
        memset(dst + (size_t)r * dst_stride, poison, chunk);
    job->dst = dst;
    job->src = src;
    job->count = count;
    job->chunk = chunk;
    job->dst_stride = dst_stride;
    job->src_stride = src_stride;
    job->to_l1 = to_l1;
    job->state = D2D_JOB_ISSUED;
    dma_inflight.job[dma_inflight.n++] = job;
    dma_counter_total += d2d_perf_read() - t0;
}

static void check_2d(uint32_t chunk, uint32_t l2_stride, int to_l1, const char *what)
{
    if (l2_stride > D2D_DMA_MAX_BYTES || (!to_l1 && chunk > l2_stride))
        d2d_fail("%s: L2 stride %lu with rows of %lu bytes (need stride <= %u; a store's rows <= stride)", what,
                 (unsigned long)l2_stride, (unsigned long)chunk, D2D_DMA_MAX_BYTES);
}

void d2d_dma_l2_to_l1_async(d2d_dma_job_t *job, void *l1, const void *l2, uint32_t bytes)
{
    dma_issue(job, (uint8_t *)l1, (const uint8_t *)l2, 1, bytes, 0, 0, 1, "d2d_dma_l2_to_l1_async");
}

void d2d_dma_l1_to_l2_async(d2d_dma_job_t *job, void *l2, const void *l1, uint32_t bytes)
{
    dma_issue(job, (uint8_t *)l2, (const uint8_t *)l1, 1, bytes, 0, 0, 0, "d2d_dma_l1_to_l2_async");
}

void d2d_dma_l2_to_l1_2d_async(d2d_dma_job_t *job, void *l1, const void *l2, uint32_t count,
                               uint32_t chunk, uint32_t l2_stride)
{
    check_2d(chunk, l2_stride, 1, "d2d_dma_l2_to_l1_2d_async");
    dma_issue(job, (uint8_t *)l1, (const uint8_t *)l2, count, chunk, chunk, l2_stride, 1,
              "d2d_dma_l2_to_l1_2d_async");
}

void d2d_dma_l1_to_l2_2d_async(d2d_dma_job_t *job, void *l2, const void *l1, uint32_t count,
                               uint32_t chunk, uint32_t l2_stride)
{
    check_2d(chunk, l2_stride, 0, "d2d_dma_l1_to_l2_2d_async");
    dma_issue(job, (uint8_t *)l2, (const uint8_t *)l1, count, chunk, l2_stride, chunk, 0,
              "d2d_dma_l1_to_l2_2d_async");
}

void d2d_dma_kick(void)
{
    /* transfers are issued (poisoned, in flight) at their *_async call */
}

void d2d_dma_kick_when(int now)
{
    (void)now; /* likewise */
}

void d2d_dma_wait(d2d_dma_job_t *job)
{
    uint32_t t0 = d2d_perf_read();
    uint32_t k = inflight_index(&dma_inflight, job);
    if (k == dma_inflight.n)
        d2d_fail("d2d_dma_wait: job %p was not issued (or was already waited for)", (void *)job);
    dma_maybe_complete_one();
    if (job->state == D2D_JOB_ISSUED)
        dma_complete(job);
    inflight_remove(&dma_inflight, k);
    job->state = D2D_JOB_WAITED;
    dma_counter_total += d2d_perf_read() - t0;
}

/* ---- L3: a separate block of memory, transfers completing at their wait like the DMA ---- */

static const uint8_t *l3_image;
static uint32_t l3_image_bytes, l3_size;
static uint8_t *l3_mem;

void d2d_l3_configure(const uint8_t *image, uint32_t image_bytes, uint32_t l3_bytes, uint8_t *scratch,
                      uint32_t scratch_bytes)
{
    (void)scratch; /* the image is in the program: copied directly */
    (void)scratch_bytes;
    l3_image = image;
    l3_image_bytes = image_bytes;
    l3_size = l3_bytes;
}

int d2d_l3_init(void)
{
    if (l3_image == NULL || l3_image_bytes > l3_size) {
        d2d_print("d2d_l3_init: no L3 image, or an image of %lu B larger than the %lu B of L3 (d2d_l3_configure)\n",
                  (unsigned long)l3_image_bytes, (unsigned long)l3_size);
        return -1;
    }
    free(l3_mem);
    l3_mem = (uint8_t *)malloc(l3_size ? l3_size : 1u); /* exactly l3_size: ASan sees a transfer past it */
    if (l3_mem == NULL) {
        d2d_print("d2d_l3_init: cannot allocate the %lu B of emulated L3\n", (unsigned long)l3_size);
        return -1;
    }
    memcpy(l3_mem, l3_image, l3_image_bytes);
    memset(l3_mem + l3_image_bytes, 0xa5, l3_size - l3_image_bytes); /* spilled activations: garbage until written */
    l3_inflight.n = 0;
    return 0;
}

static void l3_complete(d2d_l3_job_t *job)
{
    memcpy(job->dst, job->src, job->bytes);
    job->state = D2D_JOB_DONE;
}

static void l3_maybe_complete_one(void)
{
    d2d_l3_job_t *job = (d2d_l3_job_t *)inflight_pick(&l3_inflight);
    if (job != NULL && job->state == D2D_JOB_ISSUED)
        l3_complete(job);
}

static int ranges_overlap(const uint8_t *a, const uint8_t *b, uint32_t n, uint32_t m)
{
    return a < b + m && b < a + n;
}

static void l3_issue(d2d_l3_job_t *job, uint8_t *l2, uint32_t l3_addr, uint32_t bytes, uint32_t to_l3, const char *what)
{
    uint8_t *l3;
    uint32_t t0 = d2d_perf_read();
    if (l3_mem == NULL)
        d2d_fail("%s: L3 not initialised (d2d_l3_init)", what);
    if (bytes == 0 || l3_addr > l3_size || bytes > l3_size - l3_addr)
        d2d_fail("%s: L3 bytes [%lu, %lu) outside the %lu B of L3", what, (unsigned long)l3_addr,
                 (unsigned long)l3_addr + bytes, (unsigned long)l3_size);
    if (inflight_index(&l3_inflight, job) < l3_inflight.n)
        d2d_fail("%s: L3 job %p reused before its wait", what, (void *)job);
    l3_maybe_complete_one();
    if (l3_inflight.n == D2D_L3_MAX_OUTSTANDING)
        d2d_fail("%s: more than %u L3 transfers in flight", what, D2D_L3_MAX_OUTSTANDING);
    l3 = l3_mem + l3_addr;
    for (uint32_t k = 0; k < l3_inflight.n; k++) {
        const d2d_l3_job_t *o = (const d2d_l3_job_t *)l3_inflight.job[k];
        const uint8_t *o_l2 = o->to_l3 ? o->src : o->dst, *o_l3 = o->to_l3 ? o->dst : o->src;
        if (ranges_overlap(l2, o_l2, bytes, o->bytes) && (!to_l3 || !o->to_l3))
            d2d_fail("%s: its L2 bytes overlap those of an L3 transfer still in flight (%s L2): wait for that one first",
                     what, o->to_l3 ? "from" : "into");
        if (ranges_overlap(l3, o_l3, bytes, o->bytes) && (to_l3 || o->to_l3))
            d2d_fail("%s: its L3 bytes [%lu, %lu) overlap those of an L3 transfer still in flight (%s L3): wait for "
                     "that one first", what, (unsigned long)l3_addr, (unsigned long)l3_addr + bytes,
                     o->to_l3 ? "into" : "from");
    }
    job->dst = to_l3 ? l3 : l2;
    job->src = to_l3 ? l2 : l3;
    job->bytes = bytes;
    job->to_l3 = to_l3;
    job->state = D2D_JOB_ISSUED;
    memset(job->dst, (uint8_t)(xorshift(&poison_state) >> 24), bytes);
    l3_inflight.job[l3_inflight.n++] = job;
    dma_counter_total += d2d_perf_read() - t0;
}

void d2d_l3_to_l2_async(d2d_l3_job_t *job, void *l2, uint32_t l3_addr, uint32_t bytes)
{
    l3_issue(job, (uint8_t *)l2, l3_addr, bytes, 0, "d2d_l3_to_l2_async");
}

void d2d_l2_to_l3_async(d2d_l3_job_t *job, uint32_t l3_addr, const void *l2, uint32_t bytes)
{
    l3_issue(job, (uint8_t *)(uintptr_t)l2, l3_addr, bytes, 1, "d2d_l2_to_l3_async");
}

void d2d_l3_wait(d2d_l3_job_t *job)
{
    uint32_t t0 = d2d_perf_read();
    uint32_t k = inflight_index(&l3_inflight, job);
    if (k == l3_inflight.n)
        d2d_fail("d2d_l3_wait: L3 job %p was not issued (or was already waited for)", (void *)job);
    l3_maybe_complete_one();
    if (job->state == D2D_JOB_ISSUED)
        l3_complete(job);
    inflight_remove(&l3_inflight, k);
    job->state = D2D_JOB_WAITED;
    dma_counter_total += d2d_perf_read() - t0;
}

void d2d_team_fork(int n_cores, void (*fn)(void *arg), void *arg)
{
    if (n_cores < 1 || n_cores > D2D_MAX_CORES)
        d2d_fail("d2d_team_fork(%d): n_cores outside 1..%d", n_cores, D2D_MAX_CORES);
    if (in_fork)
        d2d_fail("d2d_team_fork(%d): nested fork", n_cores);
    in_fork = 1;
    team_n_cores = n_cores;
    for (int id = 0; id < n_cores; id++) {
        team_core_id = id;
        fn(arg);
    }
    team_core_id = 0;
    team_n_cores = 1;
    in_fork = 0;
}

int d2d_core_id(void)
{
    return team_core_id;
}

int d2d_n_cores(void)
{
    return team_n_cores;
}

void d2d_barrier(void)
{
}

uint32_t d2d_perf_dma(void)
{
    return dma_counter_total;
}

void d2d_print(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vprintf(fmt, ap);
    va_end(ap);
}
