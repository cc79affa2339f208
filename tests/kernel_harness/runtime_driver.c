/* runtime_driver.c -- exercises d2d_runtime.h on a sequential backend (host or rv32).
 *
 * usage: runtime_driver MODE   (on rv32 the mode comes through semihosting argv)
 *   ok             L1 bump allocation, 1D / 2D DMA both ways, team fork order, counters;
 *                  prints "ok" and returns 0, or names the first failed check and returns 1
 *   past_alloc     writes one byte past an L1 allocation inside the L1 block (ASan: poisoned)
 *   past_block     writes one byte past the end of the L1 block (ASan: heap overflow)
 *   wait_unissued  waits on a job that was never issued (the runtime aborts)
 *   dma_too_big    issues a 1D transfer over the DMA's 65535 bytes (the runtime aborts)
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "d2d_runtime.h"

#define CHECK(cond)                                                                     \
    do {                                                                                \
        if (!(cond)) {                                                                  \
            printf("check failed: %s (line %d)\n", #cond, __LINE__);                    \
            return 1;                                                                   \
        }                                                                               \
    } while (0)

static int fork_log[2 * D2D_MAX_CORES], fork_calls;

static void record_core(void *arg)
{
    (void)arg;
    fork_log[2 * fork_calls] = d2d_core_id();
    fork_log[2 * fork_calls + 1] = d2d_n_cores();
    fork_calls++;
}

static int run_ok(void)
{
    static uint8_t l2[4096], back[4096];
    d2d_dma_job_t job;
    uint8_t *a, *b;
    uint32_t t0, dma0;
    for (int i = 0; i < 4096; i++)
        l2[i] = (uint8_t)(i * 7 + 3);
    d2d_runtime_init();
    t0 = d2d_perf_read();
    dma0 = d2d_perf_dma();
    CHECK(d2d_l1_init(100 + 40) == 0);
    a = (uint8_t *)d2d_l1_alloc(100);
    b = (uint8_t *)d2d_l1_alloc(37); /* consumes D2D_ALIGN4(37) = 40: the block is full */
    CHECK(a != NULL && b != NULL && b == a + 100 && ((uintptr_t)b & 3u) == 0);
    CHECK(d2d_l1_alloc(1) == NULL);
    /* 1D in: 100 bytes. Between issue and wait the destination holds poison, and the source
     * is read at completion (the wait): a byte changed after the issue arrives changed. */
    d2d_dma_l2_to_l1_async(&job, a, l2 + 5, 100);
    CHECK(memcmp(a, l2 + 5, 100) != 0);
    l2[5 + 17] ^= 0x5a;
    d2d_dma_wait(&job);
    CHECK(memcmp(a, l2 + 5, 100) == 0);
    l2[5 + 17] ^= 0x5a;
    d2d_dma_l2_to_l1_async(&job, a, l2 + 5, 100); /* the job struct is reusable after its wait */
    d2d_dma_wait(&job);
    CHECK(memcmp(a, l2 + 5, 100) == 0);
    /* 2D in: 9 rows of 4 bytes, L2 rows 11 bytes apart -> contiguous in L1 */
    d2d_dma_l2_to_l1_2d_async(&job, b, l2 + 1, 9, 4, 11);
    d2d_dma_wait(&job);
    for (int r = 0; r < 9; r++)
        CHECK(memcmp(b + 4 * r, l2 + 1 + 11 * r, 4) == 0);
    /* 2D out: back to a strided L2 buffer, the gaps untouched */
    memset(back, 0xee, sizeof back);
    d2d_dma_l1_to_l2_2d_async(&job, back + 2, b, 9, 4, 13);
    d2d_dma_wait(&job);
    for (int i = 0; i < 9 * 13; i++) {
        const int r = i / 13, c = i % 13;
        CHECK(back[2 + i] == (c < 4 ? l2[1 + 11 * r + c] : 0xee));
    }
    /* 1D out */
    d2d_dma_l1_to_l2_async(&job, back, a, 100);
    d2d_dma_wait(&job);
    CHECK(memcmp(back, l2 + 5, 100) == 0);
    /* LIFO free, then the space is reusable */
    d2d_l1_free(b, 37);
    CHECK(d2d_l1_alloc(40) == b);
    d2d_l1_free(b, 40);
    d2d_l1_free(a, 100);
    d2d_l1_deinit();
    /* the fork runs each core id in turn and restores the master's view */
    d2d_team_fork(D2D_MAX_CORES, record_core, NULL);
    CHECK(fork_calls == D2D_MAX_CORES);
    for (int i = 0; i < D2D_MAX_CORES; i++)
        CHECK(fork_log[2 * i] == i && fork_log[2 * i + 1] == D2D_MAX_CORES);
    CHECK(d2d_core_id() == 0 && d2d_n_cores() == 1);
    d2d_barrier();
    /* counters: monotonic; the DMA share never exceeds the total */
    CHECK((uint32_t)(d2d_perf_read() - t0) >= (uint32_t)(d2d_perf_dma() - dma0));
    d2d_print("ok dma_counter %lu\n", (unsigned long)(d2d_perf_dma() - dma0));
    return 0;
}

int main(int argc, char **argv)
{
    const char *mode = argc > 1 ? argv[argc - 1] : "ok";
    if (strcmp(mode, "ok") == 0)
        return run_ok();
    if (strcmp(mode, "past_alloc") == 0 || strcmp(mode, "past_block") == 0) {
        volatile uint8_t *p;
        d2d_runtime_init();
        if (d2d_l1_init(strcmp(mode, "past_alloc") == 0 ? 64 : 16) != 0)
            return 2;
        p = (volatile uint8_t *)d2d_l1_alloc(16);
        p[16] = 1; /* one byte too far */
        d2d_print("not caught\n");
        return 0;
    }
    if (strcmp(mode, "wait_unissued") == 0) {
        d2d_dma_job_t job;
        memset(&job, 0, sizeof job);
        d2d_dma_wait(&job);
        return 0;
    }
    if (strcmp(mode, "too_many_outstanding") == 0) { /* one more than the DMA has counters */
        static uint8_t src[4], dst[D2D_DMA_MAX_OUTSTANDING + 1][4];
        static d2d_dma_job_t jobs[D2D_DMA_MAX_OUTSTANDING + 1];
        d2d_runtime_init();
        for (int i = 0; i <= D2D_DMA_MAX_OUTSTANDING; i++)
            d2d_dma_l2_to_l1_async(&jobs[i], dst[i], src, sizeof src);
        return 0;
    }
    if (strcmp(mode, "reuse_before_wait") == 0) {
        static uint8_t src[4], dst[4];
        d2d_dma_job_t job;
        d2d_runtime_init();
        d2d_dma_l2_to_l1_async(&job, dst, src, sizeof src);
        d2d_dma_l2_to_l1_async(&job, dst, src, sizeof src);
        return 0;
    }
    if (strcmp(mode, "dma_too_big") == 0) {
        static uint8_t src[70000], dst[70000];
        d2d_dma_job_t job;
        d2d_dma_l2_to_l1_async(&job, dst, src, sizeof src);
        return 0;
    }
    printf("unknown mode %s\n", mode);
    return 2;
}
