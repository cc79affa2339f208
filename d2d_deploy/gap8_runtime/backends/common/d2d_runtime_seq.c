/* d2d_runtime_seq.c -- the runtime of the two sequential emulation backends (host, rv32):
 * one core emulates the cluster. DMA is memcpy done at issue time, with the counter spent in
 * it accumulated for d2d_perf_dma; a team fork runs every core id in turn; L1 is one heap
 * block of exactly the size asked for, carved by a LIFO bump allocator. The counter itself
 * (d2d_perf_read) comes from the backend's own file.
 *
 * Misuse that GAP8 would turn into silent corruption or a hang (a wait on a job never
 * issued, a transfer over the DMA's 16-bit size, a fork inside a fork, L1 exhausted) prints
 * one line naming the call and the numbers, then aborts.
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
#define D2D_JOB_ISSUED 0x6a0b15edu
#define D2D_JOB_DONE 0x0d0e0d0eu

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

void d2d_runtime_init(void)
{
    dma_counter_total = 0;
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

/* memcpy of `count` rows of `chunk` bytes, counting what the copy costs */
static void dma_copy(d2d_dma_job_t *job, uint8_t *dst, const uint8_t *src, uint32_t count,
                     uint32_t chunk, uint32_t dst_stride, uint32_t src_stride, const char *what)
{
    uint32_t t0 = d2d_perf_read();
    if (count == 0 || chunk == 0 || (uint64_t)count * chunk > D2D_DMA_MAX_BYTES)
        d2d_fail("%s: %lu x %lu bytes is outside 1..%u bytes", what, (unsigned long)count,
                 (unsigned long)chunk, D2D_DMA_MAX_BYTES);
    for (uint32_t r = 0; r < count; r++)
        memcpy(dst + (size_t)r * dst_stride, src + (size_t)r * src_stride, chunk);
    job->state = D2D_JOB_ISSUED;
    dma_counter_total += d2d_perf_read() - t0;
}

static void check_2d(uint32_t chunk, uint32_t l2_stride, const char *what)
{
    if (l2_stride > D2D_DMA_MAX_BYTES || chunk > l2_stride)
        d2d_fail("%s: L2 stride %lu with rows of %lu bytes (need rows <= stride <= %u)", what,
                 (unsigned long)l2_stride, (unsigned long)chunk, D2D_DMA_MAX_BYTES);
}

void d2d_dma_l2_to_l1_async(d2d_dma_job_t *job, void *l1, const void *l2, uint32_t bytes)
{
    dma_copy(job, (uint8_t *)l1, (const uint8_t *)l2, 1, bytes, 0, 0, "d2d_dma_l2_to_l1_async");
}

void d2d_dma_l1_to_l2_async(d2d_dma_job_t *job, void *l2, const void *l1, uint32_t bytes)
{
    dma_copy(job, (uint8_t *)l2, (const uint8_t *)l1, 1, bytes, 0, 0, "d2d_dma_l1_to_l2_async");
}

void d2d_dma_l2_to_l1_2d_async(d2d_dma_job_t *job, void *l1, const void *l2, uint32_t count,
                               uint32_t chunk, uint32_t l2_stride)
{
    check_2d(chunk, l2_stride, "d2d_dma_l2_to_l1_2d_async");
    dma_copy(job, (uint8_t *)l1, (const uint8_t *)l2, count, chunk, chunk, l2_stride,
             "d2d_dma_l2_to_l1_2d_async");
}

void d2d_dma_l1_to_l2_2d_async(d2d_dma_job_t *job, void *l2, const void *l1, uint32_t count,
                               uint32_t chunk, uint32_t l2_stride)
{
    check_2d(chunk, l2_stride, "d2d_dma_l1_to_l2_2d_async");
    dma_copy(job, (uint8_t *)l2, (const uint8_t *)l1, count, chunk, l2_stride, chunk,
             "d2d_dma_l1_to_l2_2d_async");
}

void d2d_dma_wait(d2d_dma_job_t *job)
{
    if (job->state != D2D_JOB_ISSUED)
        d2d_fail("d2d_dma_wait: job %p was not issued", (void *)job);
    job->state = D2D_JOB_DONE;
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
