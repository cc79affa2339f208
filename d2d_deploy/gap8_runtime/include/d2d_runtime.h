/* d2d_runtime.h -- the one small runtime interface the generated network code calls.
 *
 * Four backends implement it: host and rv32 share backends/common/d2d_runtime_seq.c (the
 * sequential emulation of the cluster) plus their own counter file in backends/host|rv32/;
 * pmsis is backends/pmsis/d2d_runtime_pmsis.c.
 *  - host : gcc on x86. DMA = a copy done when the job is WAITED for, as late as a real DMA
 *           may finish; the destination is poisoned from issue to wait, so a missing or
 *           misplaced wait, or a prefetch into a buffer still being read, changes the output.
 *           With D2D_DMA_RANDOM_SEED (compile-time define, or the environment variable of that
 *           name on the host) outstanding jobs also complete at random earlier points, in
 *           random order. Team fork runs every core id in turn; L1 = ONE heap block of exactly
 *           the bytes given to d2d_l1_init, so ASan catches a tile that overflows it (and,
 *           under ASan, the not-yet-allocated rest of the block is poisoned).
 *  - rv32 : bare-metal RV32IMC under QEMU (picolibc semihost), the same emulation; the
 *           instructions retired inside the DMA calls (copies and poisoning) are accumulated
 *           separately (d2d_perf_dma) so reports can subtract them; d2d_perf_read = minstret.
 *  - pmsis: GAP8 with the GAP SDK (cluster DMA, pi_cl_team_fork, pi_cl_l1_malloc on the
 *           cluster device given to d2d_pmsis_set_cluster). Compile with -DD2D_BACKEND_PMSIS
 *           (it needs pmsis.h for the DMA job type).
 *  - gvsoc: bare-metal GAP8, no SDK (backends/gvsoc/, run on GVSoC gap8_revc): the cluster
 *           DMA programmed directly, asynchronous; forks on the 8 real cores; L1 at fixed
 *           addresses; d2d_perf_read = core 0's cycle counter, d2d_perf_dma = its cycles
 *           waiting in d2d_dma_wait. Built with -DD2D_BACKEND_GVSOC (Makefile.gvsoc). It has no
 *           L3: codegen refuses a plan with streamed params for it.
 *
 * Execution model (all backends): the per-layer tile loop runs on ONE core (the cluster
 * master, core 0): it issues DMA, waits, and calls d2d_team_fork(n_cores, fn, arg) for the
 * compute of a tile; fn runs once per core id (concurrently on GAP8, one after the other on
 * host/rv32) and the fork returns when all are done. So code inside fn must not wait for
 * another core's work of the same fork (d2d_barrier exists for GAP8-only code; on host/rv32
 * it is a no-op and cannot order work between core ids).
 *
 * DMA direction names: "l2" is the external (L2) side, "l1" the cluster-local side. Jobs are
 * issued by the *_async calls, start no later than the next d2d_dma_kick or d2d_dma_wait of
 * the issuing core, and are completed by d2d_dma_wait; one job = one transfer; the job
 * struct must stay alive and untouched until its wait, and may be reused after it. Sizes:
 * GAP8's cluster DMA (mchan) encodes sizes in 16 bits, so every transfer's total bytes and a
 * 2D transfer's L2 stride are <= 65535 (host/rv32 check this and abort with a message, so a
 * plan that breaks it fails before the board). On GAP8 a 1D transfer of 32 KiB or more, or a
 * 2D one with an L2 stride of 32 KiB or more (mchan v6's 2D fields are 15 bits), is still
 * correct but split in software: PulpOS v1 one chunk per DMA interrupt (pulp-os
 * include/pmsis/implem/dma.h), the gvsoc backend one 1D command per row on the job's one
 * counter: slower, not wrong.
 * Outstanding transfers: each holds one of the DMA's hardware counters from issue until its
 * wait returns; when none is free, the issuing core stalls until one is freed -- by a wait of
 * that same core, i.e. never. At most D2D_DMA_MAX_OUTSTANDING jobs may be outstanding at any
 * time (the target's dma.max_outstanding_transfers, passed as -D by the generated Makefiles;
 * host/rv32 abort past it).
 */
#ifndef D2D_RUNTIME_H
#define D2D_RUNTIME_H

#include <stdint.h>

#ifdef D2D_BACKEND_PMSIS
#include "pmsis.h"
#include "pmsis/drivers/hyperbus.h" /* pi_cl_hyper_req_t: an L3 job */
#endif

#ifdef __cplusplus
extern "C" {
#endif

/* Largest total bytes of one transfer and largest 2D L2 stride (GAP8 cluster DMA limit). */
#define D2D_DMA_MAX_BYTES 65535u

#ifndef D2D_DMA_MAX_OUTSTANDING
#error "define D2D_DMA_MAX_OUTSTANDING: the target's dma.max_outstanding_transfers"
#endif

/* Round a byte count up to a multiple of 4 (what d2d_l1_alloc consumes per allocation). */
#define D2D_ALIGN4(n) (((uint32_t)(n) + 3u) & ~3u)

/* An outstanding DMA transfer (contents are backend-private). */
typedef struct d2d_dma_job {
#ifdef D2D_BACKEND_PMSIS
    pi_cl_dma_cmd_t cmd;
#else
    uint8_t *dst;       /* host/rv32: the copy done at completion */
    const uint8_t *src;
    uint32_t count, chunk, dst_stride, src_stride;
    uint32_t to_l1;     /* 1: dst is the (contiguous) L1 side, 0: src is */
#endif
    uint32_t state; /* host/rv32: issued marker, checked by d2d_dma_wait */
} d2d_dma_job_t;

/* ---- init / L1 -------------------------------------------------------------------------
 * d2d_runtime_init: once, before the first layer runs (starts the perf counters where needed;
 *   on pmsis call it on the cluster master, whose cycle counter times the layers).
 * d2d_l1_init: reserves the L1 working area of `bytes` (one block; 0 on success, -1 if it
 *   cannot be had, after printing the bytes asked and the largest free block). On pmsis call
 *   it at start-up on the fabric controller, after d2d_pmsis_set_cluster (pi_cl_l1_malloc).
 * d2d_l1_alloc: bump allocation inside that block; returns a 4-byte aligned pointer and
 *   consumes D2D_ALIGN4(bytes); returns NULL (and prints why) when the block is exhausted,
 *   so size the block as the sum of D2D_ALIGN4 of the buffers.
 * d2d_l1_free: frees the most recent allocation (LIFO, same pointer and bytes as alloc).
 * d2d_l1_deinit: releases the block. */
void d2d_runtime_init(void);
int d2d_l1_init(uint32_t bytes);
void *d2d_l1_alloc(uint32_t bytes);
void d2d_l1_free(void *p, uint32_t bytes);
void d2d_l1_deinit(void);

#ifdef D2D_BACKEND_PMSIS
/* pmsis: the opened cluster device every L1 allocation uses (pi_cl_l1_malloc / pi_cl_l1_free);
 * set it on the FC after pi_cluster_open, before d2d_l1_init. */
void d2d_pmsis_set_cluster(struct pi_device *cluster);
/* pmsis: bytes of the largest block pi_cl_l1_malloc can give now (for error messages). */
uint32_t d2d_pmsis_l1_largest_free(void);
#endif

/* ---- DMA (async + wait) ---------------------------------------------------------------
 * 1D: `bytes` contiguous bytes (1..D2D_DMA_MAX_BYTES).
 * 2D: `count` rows of `chunk` bytes; on the L2 side row r starts at l2 + r * l2_stride, on the
 *     L1 side the rows are contiguous (l1 + r * chunk). count * chunk and l2_stride <=
 *     D2D_DMA_MAX_BYTES; chunk <= l2_stride for a store, while a load's rows may be longer
 *     than their stride (they then overlap in L2: a read of the same bytes twice; the tile
 *     loop's padded landing, d2d_exec.c, reads each row with its neighbours' edge pixels). */
void d2d_dma_l2_to_l1_async(d2d_dma_job_t *job, void *l1, const void *l2, uint32_t bytes);
void d2d_dma_l1_to_l2_async(d2d_dma_job_t *job, void *l2, const void *l1, uint32_t bytes);
void d2d_dma_l2_to_l1_2d_async(d2d_dma_job_t *job, void *l1, const void *l2, uint32_t count,
                               uint32_t chunk, uint32_t l2_stride);
void d2d_dma_l1_to_l2_2d_async(d2d_dma_job_t *job, void *l2, const void *l1, uint32_t count,
                               uint32_t chunk, uint32_t l2_stride);
void d2d_dma_wait(d2d_dma_job_t *job);
/* Start every transfer the calling core (the cluster master) has issued and not started.
 * gvsoc: the *_async calls only queue their commands, and a conv kernel kicks them on core 0
 * from a loop whose code is in the icache (the cluster's instruction refills and the DMA
 * share one path to L2: a miss during a transfer waits for it); a wait on a queued job kicks
 * first. host/rv32/pmsis start transfers at issue: nothing to do. Either way a kick only
 * moves the start earlier, never the data's use.
 * d2d_dma_kick_when(now): d2d_dma_kick() when now != 0; else nothing observable, but on gvsoc
 * it runs the kick's instructions on a dummy port, so a kernel that calls it at every step
 * of its loop (now = "the transfers should start here") kicks from code already in the
 * icache. */
void d2d_dma_kick(void);
void d2d_dma_kick_when(int now);

/* ---- L3 (HyperRAM) <-> L2 ------------------------------------------------------------
 * L3 is a memory of its own, addressed by byte offsets from 0 (the plan's L3 addresses). The
 * generated project's L3 image (l3_image.bin: the packed params of the streamed layers, at the
 * plan's offsets) is L3 bytes [0, image_bytes); activations spilled to L3 live after it.
 * d2d_l3_configure: before d2d_l3_init, says what to load: host/rv32 `image` = the image
 *   embedded in the program (l3_image.c), pmsis NULL (the image is the file l3_image.bin of
 *   the flash's read-only file system, image_bytes its size, checked); l3_bytes = the L3 the
 *   plan uses (image + spilled activations); scratch = scratch_bytes of L2 that d2d_l3_init may
 *   use as it likes (pmsis: the flash -> HyperRAM bounce buffer; network.c passes the arena,
 *   unused before the first frame, so the start-up needs no L2 beyond the plan's).
 * d2d_l3_init: makes the image readable at L3 address 0 (host/rv32: a block of l3_bytes
 *   holding a copy of the image; pmsis: opens the HyperRAM, allocates l3_bytes, copies the
 *   image from flash). 0, or -1 after printing the reason. On pmsis call it on the FC at
 *   start-up (d2d_network_init does).
 * d2d_l3_to_l2_async / d2d_l2_to_l3_async: start one copy of `bytes` (>= 1) between L2 and
 *   L3 [l3_addr, l3_addr + bytes) (inside l3_bytes); d2d_l3_wait completes it. As with the
 *   DMA, the job must stay untouched until its wait and may be reused after it. host/rv32:
 *   the copy is made AT THE WAIT (with D2D_DMA_RANDOM_SEED possibly earlier), the destination
 *   is poisoned from issue to wait, and a job reused before its wait, a wait on a job never
 *   issued, a transfer outside L3, or two transfers in flight whose L2 or L3 bytes overlap
 *   (one of them writing those bytes) abort with a message. pmsis: the PMSIS HyperBus
 *   driver's cluster requests (pi_cl_hyper_read/write + their wait), issued on the cluster
 *   master. */
typedef struct d2d_l3_job {
#ifdef D2D_BACKEND_PMSIS
    pi_cl_hyper_req_t req;
#else
    uint8_t *dst; /* host/rv32: the copy done at completion */
    const uint8_t *src;
    uint32_t bytes;
    uint32_t to_l3; /* 1: dst is in L3, 0: src is */
#endif
    uint32_t state; /* host/rv32: issued marker, checked by d2d_l3_wait */
} d2d_l3_job_t;

void d2d_l3_configure(const uint8_t *image, uint32_t image_bytes, uint32_t l3_bytes, uint8_t *scratch,
                      uint32_t scratch_bytes);
int d2d_l3_init(void);
void d2d_l3_to_l2_async(d2d_l3_job_t *job, void *l2, uint32_t l3_addr, uint32_t bytes);
void d2d_l2_to_l3_async(d2d_l3_job_t *job, uint32_t l3_addr, const void *l2, uint32_t bytes);
void d2d_l3_wait(d2d_l3_job_t *job);

/* ---- team ------------------------------------------------------------------------------
 * d2d_team_fork: runs fn(arg) on core ids 0..n_cores-1 (1 <= n_cores <= D2D_MAX_CORES) and
 *   returns when all have returned; no nested forks. d2d_core_id / d2d_n_cores: inside fn,
 *   this core's id and the fork's n_cores (outside a fork d2d_core_id() is 0, the master, and
 *   d2d_n_cores() is 1 on host/rv32, undefined on pmsis). d2d_barrier: all cores of the fork
 *   (GAP8); no-op on host/rv32. */
#define D2D_MAX_CORES 8
void d2d_team_fork(int n_cores, void (*fn)(void *arg), void *arg);
int d2d_core_id(void);
int d2d_n_cores(void);
void d2d_barrier(void);

/* ---- performance and reports -----------------------------------------------------------
 * d2d_perf_read: a free-running counter, compare two reads (unsigned wrap-around is fine):
 *   rv32 = minstret (retired instructions, exact under QEMU -icount), pmsis = cluster cycles,
 *   host = CPU time in microseconds (informational only).
 * d2d_perf_dma: the part of d2d_perf_read spent inside the DMA calls since start (rv32: the
 *   memcpy emulation's instructions; host: its microseconds; pmsis: 0, the DMA engine runs
 *   in parallel) -- subtract its difference to get the kernels' own count.
 * d2d_print: printf-style output for reports (host/rv32: stdout, which QEMU's semihosting
 *   sends to its stderr when stdout is not a terminal; pmsis: PulpOS's vprintf, gap8/rtos/
 *   pulp/pulp-os/libs/io/fprintf.c, to the UART with io=uart or the debug bridge). */
uint32_t d2d_perf_read(void);
uint32_t d2d_perf_dma(void);
void d2d_print(const char *fmt, ...);

#ifdef __cplusplus
}
#endif

#endif /* D2D_RUNTIME_H */
