/* d2d_gvsoc.h -- what the bare-metal GAP8 backend (GVSoC gap8_revc) offers beyond
 * d2d_runtime.h: the program entry it calls, per-core performance records, stack use, exit.
 *
 * Boot (crt0.S, d2d_runtime_gvsoc.c): the FC powers the cluster up and starts cores
 * 0..D2D_CORES-1; core 0 (the cluster master) calls d2d_gvsoc_main() and ends the simulation
 * with its return value as exit status; cores 1.. wait for forks. Build flags (Makefile.gvsoc,
 * from the target file): -DD2D_CORES=n -DD2D_STACK0=bytes -DD2D_STACK=bytes
 * -DD2D_L1_CTRL_BYTES=bytes -DD2D_L1_HEAP_BYTES=bytes (the plan's L1 tile budget).
 */
#ifndef D2D_GVSOC_H
#define D2D_GVSOC_H

#include <stdint.h>

/* Counters of one core, summed over the team forks since the last reset: the part of each
 * fork in which the core ran the forked function (RI5CY PCCR events 0, 1, 2). */
typedef struct d2d_gvsoc_core_perf {
    uint32_t cycles;
    uint32_t instr;
    uint32_t ld_stall; /* cycles lost to load-use hazards and TCDM contention */
} d2d_gvsoc_core_perf_t;

/* Provided by the program (the verify harness): runs on cluster core 0; returns exit status. */
int d2d_gvsoc_main(void);

/* Core `core`'s record (0 <= core < D2D_CORES), and clearing all of them. */
d2d_gvsoc_core_perf_t d2d_gvsoc_core_perf(int core);
void d2d_gvsoc_core_perf_reset(void);
/* DMA jobs completed before their d2d_dma_wait because all 16 mchan counters were busy. */
uint32_t d2d_gvsoc_dma_forced_waits(void);
/* Highest stack use of core `core` so far, in bytes (its stack is painted at boot), and the
 * size of its stack: a use equal to the size means the stack's last word was written, so it
 * may have overflowed into the next core's. */
uint32_t d2d_gvsoc_stack_used(int core);
uint32_t d2d_gvsoc_stack_bytes(int core);
/* Bytes of output: raw, no formatting (for bulk dumps). */
void d2d_gvsoc_write(const char *s, uint32_t n);
/* Ends the simulation with `status` (gapy's exit code). */
void d2d_gvsoc_exit(int status) __attribute__((noreturn));

#endif /* D2D_GVSOC_H */
