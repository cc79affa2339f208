/* gvsoc_runtime_test.c -- exercises runtime/backends/gvsoc on GVSoC gap8_revc, bare metal.
 * Built with -DD2D_TEST_MODE=<mode> (tests/test_gvsoc.py):
 *   1 ok       barrier: 200 rounds on 1..8 cores, each core waits a core- and round-dependent
 *              time, writes its slot, d2d_barrier, then checks every slot of the round (without
 *              the barrier a core running ahead sees an old value);
 *              2D DMA both ways against a CPU copy, with an L2 stride of 40 and of 40,000 B
 *              (over mchan's 15-bit stride field: pushed row by row); 40 outstanding 1D jobs (more than mchan's
 *              16 counters, each kicked: the oldest complete early) each waited for once; counters move;
 *              d2d_dma_kick_when(0) (the kernels' rehearsal) starts nothing and leaves a transfer
 *              in flight intact, d2d_dma_kick_when(1) starts the queued one.
 *              Prints "gvsoc runtime ok", exit 0; else names the failed check, exit 1.
 *   2 reissue  issues a job twice without its wait (the runtime stops with status 3)
 *   3 unissued waits on a job never issued (status 3)
 */
#include <stdint.h>
#include <string.h>

#include "d2d_gvsoc.h"
#include "d2d_runtime.h"

#define CHECK(cond)                                                                     \
    do {                                                                                \
        if (!(cond)) {                                                                  \
            d2d_print("check failed: %s (line %d)\n", #cond, __LINE__);                 \
            return 1;                                                                   \
        }                                                                               \
    } while (0)

#define ROUNDS 200
#define ROWS 13
#define CHUNK 24
#define STRIDE 40
#define JOBS 40
#define WIDE_ROWS 3
#define WIDE_STRIDE 40000u

static volatile uint32_t *slots; /* in L1: one word per core */
static volatile uint32_t bad;     /* in L2: set by a core that saw a wrong slot */
static uint8_t l2_src[ROWS * STRIDE], l2_dst[ROWS * STRIDE], l2_many[JOBS * 16];
static uint8_t l2_wide_src[(WIDE_ROWS - 1) * WIDE_STRIDE + CHUNK], l2_wide_dst[sizeof l2_wide_src];

static void barrier_rounds(void *arg)
{
    const uint32_t n = (uint32_t)d2d_n_cores(), me = (uint32_t)d2d_core_id();
    (void)arg;
    for (uint32_t r = 1; r <= ROUNDS; r++) {
        /* a core- and round-dependent delay, so the cores do not run in lockstep */
        for (volatile uint32_t d = 0; d < ((me * 7u + r * 3u) % 11u) * 8u; d++)
            ;
        slots[me] = r * 16u + me;
        d2d_barrier();
        for (uint32_t i = 0; i < n; i++)
            if (slots[i] != r * 16u + i)
                bad = 1;
        d2d_barrier(); /* nobody overwrites a slot before everyone has read it */
    }
}

/* rows x CHUNK bytes `stride` apart in L2 (src) -> packed in L1 (tile) -> back to L2 (dst):
 * every row arrives, and the gap between rows of dst stays untouched. */
static int dma_2d_round_trip(uint8_t *tile, const uint8_t *src, uint8_t *dst, uint32_t rows, uint32_t stride)
{
    d2d_dma_job_t job;
    d2d_dma_l2_to_l1_2d_async(&job, tile, src, rows, CHUNK, stride);
    d2d_dma_wait(&job);
    for (uint32_t r = 0; r < rows; r++)
        CHECK(memcmp(tile + r * CHUNK, src + r * stride, CHUNK) == 0);
    memset(dst, 0xee, (rows - 1) * stride + CHUNK);
    d2d_dma_l1_to_l2_2d_async(&job, dst, tile, rows, CHUNK, stride);
    d2d_dma_wait(&job);
    for (uint32_t r = 0; r < rows; r++) {
        CHECK(memcmp(dst + r * stride, src + r * stride, CHUNK) == 0);
        if (r + 1 < rows)
            CHECK(dst[r * stride + CHUNK] == 0xee);
    }
    return 0;
}

static int test_ok(void)
{
    d2d_dma_job_t many[JOBS];
    uint8_t *l1;
    uint32_t t0 = d2d_perf_read();
    d2d_runtime_init();
    CHECK(d2d_l1_init(4096) == 0);
    l1 = (uint8_t *)d2d_l1_alloc(4096);
    CHECK(l1 != NULL);
    slots = (volatile uint32_t *)(void *)l1;
    for (int n = 1; n <= D2D_MAX_CORES; n++) {
        bad = 0;
        d2d_team_fork(n, barrier_rounds, NULL);
        CHECK(bad == 0);
    }
    /* 2D: ROWS rows of CHUNK bytes, STRIDE apart in L2, packed in L1; and back. Then with an
     * L2 stride mchan's 2D command cannot hold (pushed row by row) */
    for (uint32_t i = 0; i < sizeof l2_src; i++)
        l2_src[i] = (uint8_t)(i * 7u + 3u);
    CHECK(dma_2d_round_trip(l1 + 64, l2_src, l2_dst, ROWS, STRIDE) == 0);
    for (uint32_t r = 0; r < WIDE_ROWS; r++)
        for (uint32_t k = 0; k < CHUNK; k++)
            l2_wide_src[r * WIDE_STRIDE + k] = (uint8_t)(r * 31u + k * 5u + 1u);
    CHECK(dma_2d_round_trip(l1 + 64, l2_wide_src, l2_wide_dst, WIDE_ROWS, WIDE_STRIDE) == 0);
    /* more jobs in flight than counters: each started at once by a kick (else they wait in
     * the backend's queue, which starts them only when it is full or at a wait) */
    for (uint32_t k = 0; k < JOBS; k++) {
        memset(l1 + 1024 + 16 * k, (int)k, 16);
        d2d_dma_l1_to_l2_async(&many[k], l2_many + 16 * k, l1 + 1024 + 16 * k, 16);
        d2d_dma_kick();
    }
    for (uint32_t k = 0; k < JOBS; k++)
        d2d_dma_wait(&many[k]);
    for (uint32_t k = 0; k < JOBS * 16; k++)
        CHECK(l2_many[k] == (uint8_t)(k / 16));
    /* the rehearsal: one job in flight (kicked, not waited), one queued; 50 rehearsals and a
     * wait long enough for any transfer must leave the queued one's L1 bytes untouched */
    memset(l1 + 2048, 0x5a, 64);
    memset(l1 + 3072, 0xa5, 64);
    for (uint32_t k = 0; k < 64; k++)
        l2_many[k] = (uint8_t)(k + 1u);
    d2d_dma_l1_to_l2_async(&many[0], l2_many + 256, l1 + 3072, 64);
    d2d_dma_kick();
    d2d_dma_l2_to_l1_async(&many[1], l1 + 2048, l2_many, 64);
    for (int k = 0; k < 50; k++)
        d2d_dma_kick_when(0);
    for (uint32_t t1 = d2d_perf_read(); d2d_perf_read() - t1 < 5000;)
        ;
    for (uint32_t k = 0; k < 64; k++)
        CHECK(l1[2048 + k] == 0x5a);
    d2d_dma_kick_when(1);
    d2d_dma_wait(&many[1]);
    d2d_dma_wait(&many[0]);
    for (uint32_t k = 0; k < 64; k++)
        CHECK(l1[2048 + k] == (uint8_t)(k + 1u) && l2_many[256 + k] == 0xa5);
    CHECK(d2d_gvsoc_dma_forced_waits() >= JOBS - 16);
    CHECK(d2d_perf_read() - t0 > 1000);
    d2d_l1_free(l1, 4096);
    d2d_print("gvsoc runtime ok: forced waits %u\n", d2d_gvsoc_dma_forced_waits());
    return 0;
}

int d2d_gvsoc_main(void)
{
    d2d_dma_job_t job;
    static uint8_t l2_buf[64];
    uint8_t *l1;
    if (D2D_TEST_MODE == 1)
        return test_ok();
    d2d_l1_init(256);
    l1 = (uint8_t *)d2d_l1_alloc(256);
    memset(&job, 0, sizeof job);
    if (D2D_TEST_MODE == 2) {
        d2d_dma_l2_to_l1_async(&job, l1, l2_buf, 64);
        d2d_dma_l2_to_l1_async(&job, l1, l2_buf, 64);
    } else {
        d2d_dma_wait(&job);
    }
    d2d_print("misuse was not stopped\n");
    return 0;
}
