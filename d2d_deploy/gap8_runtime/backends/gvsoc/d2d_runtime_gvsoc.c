/* d2d_runtime_gvsoc.c -- d2d_runtime.h on a bare GAP8 (GVSoC gap8_revc), no SDK, no OS.
 *
 * Hardware facts (GAP8 rev C, as modelled by GVSoC; ../shared/GVSOC.md):
 *  - FC boot: the ROM loads the ELF into L2 and starts the FC at _start (crt0.S). The FC
 *    powers the cluster up (APB SOC CL_BYPASS / CL_ISOLATE), enables the cluster icache,
 *    paints the cluster stacks, gives cores 0..D2D_CORES-1 the vector table as boot address
 *    and enables their fetch, then sleeps; cluster core 0 ends the simulation.
 *  - L1 (TCDM, 0x10000000) has fixed addresses, never a loadable segment: [0, CTRL) this
 *    file's control block, [CTRL, CTRL + HEAP) the tile block of d2d_l1_init, then the
 *    stacks up to the L1 end (core 0 D2D_STACK0 bytes at the top, each other core D2D_STACK
 *    below), so CTRL + HEAP + stacks is the target file's L1 total.
 *  - Team fork: core 0 publishes (fn, arg, n_cores) in L1 and bumps a generation counter;
 *    cores 1..D2D_CORES-1 spin on it, run fn if their id < n_cores and post the generation
 *    back; core 0 runs its own share and then waits for every worker's post.
 *  - Barrier (software; RI5CY has no atomics): each core counts the barriers it reached in
 *    its own L1 word, then waits until every core of the fork has reached as many. The
 *    counts are cleared before each fork, so forks of different sizes do not mix.
 *  - Cluster DMA (mchan v6, seen from a cluster core at 0x00204400): reading CMD allocates
 *    one of 16 transfer counters; the command word (bytes | EXT2LOC << 16 | INC << 17 |
 *    2D << 18), the L1 address, the L2 address and, for 2D, (L2 stride << 16 | bytes per
 *    row) follow; STATUS bit t is set while counter t has bytes pending; writing 1 << t to
 *    STATUS frees it. The 2D stride and row fields are 15 bits wide (gap_archi mchan_v6.h):
 *    a 2D transfer with an L2 stride above 32767 is pushed as one 1D command per row, all on
 *    its one counter (dma_push_rows). Transfers run while the cores compute: the wait is
 *    what orders them. When all 16 counters are in use, the oldest outstanding job is
 *    completed early (counted in d2d_gvsoc_dma_forced_waits) so the allocation cannot
 *    deadlock; its later d2d_dma_wait returns at once.
 *  - Deferred start (d2d_dma_kick, d2d_dma_kick_when): the *_async calls only queue their
 *    commands in L1 (smallest first; the counter is reserved at issue); a kernel's kick on
 *    core 0, a wait on a queued job, or a full queue pushes them to mchan. Why: the cluster
 *    reaches L2 through one 4 B/cycle router shared by the DMA and the icache refills, and
 *    mchan's L1 side runs ahead of it, so a transfer books the router for its whole length at
 *    once: an icache miss while a transfer runs waits for the rest of it (GVSoC gap8_revc:
 *    up to ~7 k cycles, the refills one at a time), and the 4 KiB shared icache replaces a
 *    random way, so every cold line fetched (the kick's own included) may evict a line that
 *    another core then refetches behind the transfer. Hence the kernels start the transfers
 *    from a loop whose code is in the icache, and the kick is short and rehearsed there
 *    (d2d_dma_kick_when(0) runs the same instructions on a dummy port).
 *  - Counters: RI5CY PCCR 0 cycles, 1 instructions, 2 load stalls, all enabled and running
 *    on every core from boot. d2d_perf_read = core 0's cycles; d2d_perf_dma = cycles core 0
 *    spent inside d2d_dma_wait (waiting for transfers).
 * Misuse that would silently corrupt on the chip (a wait on a job never issued, a job
 * reissued before its wait, a transfer over the DMA limits, a nested fork) prints one line
 * and ends the simulation with status 3.
 */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include "d2d_gvsoc.h"
#include "d2d_runtime.h"

#if !defined(D2D_CORES) || !defined(D2D_STACK0) || !defined(D2D_STACK) || !defined(D2D_L1_CTRL_BYTES) || \
    !defined(D2D_L1_HEAP_BYTES)
#error "build with -DD2D_CORES -DD2D_STACK0 -DD2D_STACK -DD2D_L1_CTRL_BYTES -DD2D_L1_HEAP_BYTES (Makefile.gvsoc)"
#endif

#define REG32(a) (*(volatile uint32_t *)(a))
#define APB_SOC 0x1A104000u
#define APB_CL_ISOLATE (APB_SOC + 0x0Cu)
#define APB_CL_BYPASS (APB_SOC + 0x70u)
#define APB_CORESTATUS (APB_SOC + 0xA0u)
#define CL_FETCH_EN 0x10200008u
#define CL_BOOTADDR(i) (0x10200040u + 4u * (uint32_t)(i))
#define CL_ICACHE_CTRL 0x10201400u
#define STDOUT_BASE 0x1A110000u
#define DMA_CMD 0x00204400u
#define DMA_STATUS 0x00204404u
#define DMA_COUNTERS 16
#define DMA_2D_STRIDE_MAX 32767u
#define L1_BASE 0x10000000u
#define L1_END 0x10010000u
#define STACK_PAINT 0x57ac57acu

#define JOB_ISSUED 0x6a0b1500u /* | counter id */
#define JOB_QUEUED (JOB_ISSUED + DMA_COUNTERS) /* in the queue, not yet pushed to mchan */
#define JOB_DONE 0x0d0e0d0eu
#define JOB_DONE_EARLY 0x0d0ea71eu

/* A queued transfer: its mchan command words (w2d = 0: a 1D command) and issue order. */
typedef struct {
    d2d_dma_job_t *job;
    uint32_t cmd, l1, l2, w2d, seq;
} dma_command_t;

/* The L1 control block (at L1_BASE; all cores read and write it). */
typedef struct {
    volatile uint32_t gen;                 /* fork generation, bumped by core 0 */
    void (*volatile fn)(void *);
    void *volatile arg;
    volatile int32_t n_cores;
    volatile uint32_t done[D2D_MAX_CORES]; /* worker i: last generation it finished */
    volatile uint32_t bar[D2D_MAX_CORES];  /* barriers reached in this fork */
    d2d_gvsoc_core_perf_t perf[D2D_MAX_CORES];
    /* core 0's own state, here rather than in L2 (a cluster core reads L1 in 1 cycle) */
    uint32_t l1_size, l1_used, dma_wait_cycles, dma_forced, dma_busy, dma_next_seq;
    int32_t in_fork;
    d2d_dma_job_t *dma_owner[DMA_COUNTERS];
    uint32_t dma_seq[DMA_COUNTERS];
    uint32_t dma_queued; /* commands in dma_queue (by size), started by the next d2d_dma_kick */
    dma_command_t dma_queue[DMA_COUNTERS];
    /* where d2d_dma_kick_when(0) writes instead of mchan and the job records */
    volatile uint32_t dry_port;
    uint32_t dry_state, dry_seq[DMA_COUNTERS];
    d2d_dma_job_t *dry_owner[DMA_COUNTERS];
} l1_ctrl_t;

#define CTRL ((l1_ctrl_t *)L1_BASE)
#define L1_HEAP ((uint8_t *)(L1_BASE + D2D_L1_CTRL_BYTES))
#define STACK_TOP(i) ((L1_END - ((i) == 0 ? 0u : D2D_STACK0 + ((uint32_t)(i)-1u) * D2D_STACK)) & ~15u)
#define STACK_BOTTOM(i) (L1_END - D2D_STACK0 - (uint32_t)(i) * D2D_STACK)

typedef char d2d_ctrl_fits[(sizeof(l1_ctrl_t) <= D2D_L1_CTRL_BYTES) ? 1 : -1];
typedef char d2d_l1_fits[(D2D_L1_CTRL_BYTES + D2D_L1_HEAP_BYTES + D2D_STACK0 + (D2D_CORES - 1) * D2D_STACK <=
                          L1_END - L1_BASE) ? 1 : -1];

extern char __vectors[];


static inline uint32_t hartid(void)
{
    uint32_t v;
    __asm__ volatile("csrr %0, 0xF14" : "=r"(v));
    return v;
}

#define PCCR(n) ({ uint32_t v_; __asm__ volatile("csrr %0, %1" : "=r"(v_) : "i"(0x780 + (n))); v_; })

static void perf_start_all(void)
{
    __asm__ volatile("csrw 0x79F, zero");                   /* clear all counters */
    __asm__ volatile("csrw 0x7A0, %0" ::"r"(0x7u));        /* events: cycles, instr, ld stall */
    __asm__ volatile("csrw 0x7A1, %0" ::"r"(1u));          /* run */
}

/* ---- output -------------------------------------------------------------------------- */

static void out_char(char c)
{
    uint32_t h = hartid();
    REG32(STDOUT_BASE + (((h >> 5) & 0x3fu) << 7) + ((h & 0x1fu) << 3)) = (uint32_t)(uint8_t)c;
}

void d2d_gvsoc_write(const char *s, uint32_t n)
{
    uint32_t h = hartid();
    volatile uint32_t *port = (volatile uint32_t *)(STDOUT_BASE + (((h >> 5) & 0x3fu) << 7) + ((h & 0x1fu) << 3));
    for (uint32_t i = 0; i < n; i++)
        *port = (uint32_t)(uint8_t)s[i];
}

static void out_unsigned(uint32_t v, uint32_t base)
{
    char b[11];
    int n = 0;
    do {
        uint32_t d = v % base;
        b[n++] = (char)(d < 10 ? '0' + d : 'a' + d - 10);
        v /= base;
    } while (v);
    while (n)
        out_char(b[--n]);
}

/* printf subset: %d %i %u %x %s %c %p %% with an optional l (int and long are 32 bits). */
static void out_format(const char *fmt, va_list ap)
{
    for (; *fmt; fmt++) {
        if (*fmt != '%') {
            out_char(*fmt);
            continue;
        }
        fmt++;
        while (*fmt == 'l')
            fmt++;
        switch (*fmt) {
        case 'd':
        case 'i': {
            int32_t v = va_arg(ap, int32_t);
            if (v < 0) {
                out_char('-');
                out_unsigned(0u - (uint32_t)v, 10);
            } else {
                out_unsigned((uint32_t)v, 10);
            }
            break;
        }
        case 'u': out_unsigned(va_arg(ap, uint32_t), 10); break;
        case 'x': out_unsigned(va_arg(ap, uint32_t), 16); break;
        case 'p': out_char('0'); out_char('x'); out_unsigned((uint32_t)(uintptr_t)va_arg(ap, void *), 16); break;
        case 'c': out_char((char)va_arg(ap, int)); break;
        case 's': for (const char *s = va_arg(ap, const char *); *s; s++) out_char(*s); break;
        case '%': out_char('%'); break;
        default: out_char('?'); break;
        }
        if (*fmt == '\0')
            break;
    }
}

void d2d_print(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    out_format(fmt, ap);
    va_end(ap);
}

void d2d_gvsoc_exit(int status)
{
    REG32(APB_CORESTATUS) = 0x80000000u | (uint32_t)status;
    for (;;)
        __asm__ volatile("wfi");
}

static void fail(const char *fmt, ...) __attribute__((noreturn));
static void fail(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    d2d_print("d2d runtime error: ");
    out_format(fmt, ap);
    out_char('\n');
    va_end(ap);
    d2d_gvsoc_exit(3);
}

/* ---- boot ------------------------------------------------------------------------------ */

void d2d_gvsoc_fc_main(void)
{
    uint32_t byp = REG32(APB_CL_BYPASS);
    byp |= (1u << 0) | (1u << 9) | (1u << 13); /* bypass PMU and clock control, hold reset */
    REG32(APB_CL_BYPASS) = byp;
    byp |= 1u << 3; /* cluster power on */
    REG32(APB_CL_BYPASS) = byp;
    for (volatile int i = 0; i < 100; i++)
        ;
    REG32(APB_CL_ISOLATE) = 0;
    byp &= ~(1u << 13); /* release reset */
    REG32(APB_CL_BYPASS) = byp;
    byp &= ~(1u << 10); /* ungate the clock */
    REG32(APB_CL_BYPASS) = byp;
    for (volatile int i = 0; i < 100; i++)
        ;
    for (uint32_t *p = (uint32_t *)L1_BASE; p < (uint32_t *)(L1_BASE + D2D_L1_CTRL_BYTES); p++)
        *p = 0;
    for (uint32_t *p = (uint32_t *)STACK_BOTTOM(D2D_CORES - 1); p < (uint32_t *)L1_END; p++)
        *p = STACK_PAINT;
    REG32(CL_ICACHE_CTRL) = 0xFFFFFFFFu;
    for (int i = 0; i < D2D_CORES; i++)
        REG32(CL_BOOTADDR(i)) = (uint32_t)(uintptr_t)__vectors;
    REG32(CL_FETCH_EN) = (1u << D2D_CORES) - 1u;
    for (;;)
        __asm__ volatile("wfi");
}

static void run_share(int core)
{
    l1_ctrl_t *c = CTRL;
    if (core >= c->n_cores)
        return;
    uint32_t c0 = PCCR(0), i0 = PCCR(1), s0 = PCCR(2);
    c->fn(c->arg);
    uint32_t c1 = PCCR(0), i1 = PCCR(1), s1 = PCCR(2);
    c->perf[core].cycles += c1 - c0;
    c->perf[core].instr += i1 - i0;
    c->perf[core].ld_stall += s1 - s0;
}

void d2d_gvsoc_cluster_main(int core)
{
    perf_start_all();
    if (core == 0)
        d2d_gvsoc_exit(d2d_gvsoc_main());
    uint32_t seen = 0;
    for (;;) {
        uint32_t g;
        while ((g = CTRL->gen) == seen)
            ;
        seen = g;
        __asm__ volatile("" ::: "memory");
        run_share(core);
        CTRL->done[core] = g;
    }
}

/* ---- init / L1 ------------------------------------------------------------------------- */

void d2d_runtime_init(void)
{
    CTRL->dma_wait_cycles = 0;
    CTRL->dma_forced = 0;
}

int d2d_l1_init(uint32_t bytes)
{
    if (bytes > D2D_L1_HEAP_BYTES) {
        d2d_print("d2d_l1_init(%u): more than the %u B L1 tile block\n", bytes, (uint32_t)D2D_L1_HEAP_BYTES);
        return -1;
    }
    CTRL->l1_size = bytes;
    CTRL->l1_used = 0;
    return 0;
}

void *d2d_l1_alloc(uint32_t bytes)
{
    uint32_t take = D2D_ALIGN4(bytes);
    if (take > CTRL->l1_size - CTRL->l1_used) {
        d2d_print("d2d_l1_alloc(%u): L1 exhausted (%u of %u bytes used)\n", bytes, CTRL->l1_used, CTRL->l1_size);
        return NULL;
    }
    uint8_t *p = L1_HEAP + CTRL->l1_used;
    CTRL->l1_used += take;
    return p;
}

void d2d_l1_free(void *p, uint32_t bytes)
{
    uint32_t take = D2D_ALIGN4(bytes);
    if (take > CTRL->l1_used || (uint8_t *)p != L1_HEAP + (CTRL->l1_used - take))
        fail("d2d_l1_free(%p, %u): not the most recent L1 allocation", p, bytes);
    CTRL->l1_used -= take;
}

void d2d_l1_deinit(void)
{
    CTRL->l1_size = CTRL->l1_used = 0;
}

/* ---- DMA ------------------------------------------------------------------------------- */

/* Wait for counter tid's bytes (the cycles spent count as DMA wait) and free it. */
static void counter_wait_free(uint32_t tid)
{
    uint32_t t0 = PCCR(0);
    while (REG32(DMA_STATUS) & (1u << tid))
        ;
    CTRL->dma_wait_cycles += PCCR(0) - t0;
    REG32(DMA_STATUS) = 1u << tid;
    CTRL->dma_owner[tid] = NULL;
    CTRL->dma_busy--;
}

/* The refusals of dma_issue, out of its path (the code of the tile loop shares the cluster's
 * 4 KiB icache with the kernels, so the issue path is kept short). */
static const char *const dma_call_name[4] = {"d2d_dma_l1_to_l2_async", "d2d_dma_l2_to_l1_async",
                                             "d2d_dma_l1_to_l2_2d_async", "d2d_dma_l2_to_l1_2d_async"};

static void __attribute__((noinline, cold)) dma_refuse(const d2d_dma_job_t *job, uint32_t call, uint32_t rows,
                                                       uint32_t chunk, uint32_t stride)
{
    const char *what = dma_call_name[call];
    if (job->state - JOB_ISSUED <= DMA_COUNTERS)
        fail("%s: job %p issued again before its d2d_dma_wait", what, (const void *)job);
    if (rows * chunk == 0 || rows * chunk > D2D_DMA_MAX_BYTES)
        fail("%s: %u bytes is outside 1..%u", what, rows * chunk, (uint32_t)D2D_DMA_MAX_BYTES);
    fail("%s: L2 stride %u with rows of %u bytes (needs stride <= %u; a store's rows <= stride)", what, stride, chunk,
         (uint32_t)D2D_DMA_MAX_BYTES);
}

/* All 16 counters are in use: complete the oldest job so the allocation cannot block forever. */
static void __attribute__((noinline)) dma_free_oldest(void)
{
    uint32_t oldest = 0;
    for (uint32_t t = 1; t < DMA_COUNTERS; t++)
        if (CTRL->dma_seq[t] - CTRL->dma_seq[oldest] > 0x80000000u)
            oldest = t;
    d2d_dma_job_t *victim = CTRL->dma_owner[oldest];
    counter_wait_free(oldest);
    victim->state = JOB_DONE_EARLY;
    CTRL->dma_forced++;
}

/* A 2D transfer whose L2 stride does not fit mchan's 15-bit field: its rows as 1D commands,
 * all on the counter just allocated (a command pushed without reading CMD again joins the
 * counter read last: PulpOS's "merge", gvsoc mchan_v6_impl.cpp current_counter), so the
 * job's one wait covers all of them. The core stalls on a full command queue (2 deep) until
 * the DMA takes the next command: correct, and rare (rows of 32 KiB apart). */
static void __attribute__((noinline)) dma_push_rows(uint32_t l1, uint32_t l2, uint32_t ext2loc, uint32_t rows,
                                                    uint32_t chunk, uint32_t stride)
{
    uint32_t cmd = chunk | (ext2loc << 16) | (1u << 17);
    for (uint32_t r = 0; r < rows; r++) {
        REG32(DMA_CMD) = cmd;
        REG32(DMA_CMD) = l1 + r * chunk;
        REG32(DMA_CMD) = l2 + r * stride;
    }
}

/* Allocate a counter (reading CMD) for `job`, whose command words follow on the same one. */
static inline uint32_t counter_take(d2d_dma_job_t *job)
{
    if (CTRL->dma_busy == DMA_COUNTERS)
        dma_free_oldest();
    uint32_t tid = REG32(DMA_CMD);
    __asm__ volatile("" ::: "memory");
    CTRL->dma_owner[tid] = job;
    CTRL->dma_busy++;
    CTRL->dma_seq[tid] = CTRL->dma_next_seq++;
    job->state = JOB_ISSUED + tid;
    return tid;
}

/* The queue in order (smallest first: a refill that meets a small transfer waits less). Every
 * counter was reserved at issue (dma_busy counts queued jobs), so CMD always has one free.
 * One path for both: with now == 0 the same instructions go to the dry_* words, so a kernel
 * can call this at every step of its loop and find its lines in the icache at the real kick;
 * kept short, as the lines it does fetch evict others (file header). */
void d2d_dma_kick_when(int now)
{
    l1_ctrl_t *c = CTRL;
    const uint32_t n = c->dma_queued;
    if (n == 0)
        return;
    uint32_t on = 0u - (uint32_t)(now != 0);
    __asm__("" : "+r"(on)); /* a mask, not a branch: GCC would split the loop in two */
#define D2D_PICK(real, dry) ((((uintptr_t)(real)) & on) | (((uintptr_t)(dry)) & ~on))
    volatile uint32_t *const port = (volatile uint32_t *)D2D_PICK(DMA_CMD, &c->dry_port);
    d2d_dma_job_t **const owner = (d2d_dma_job_t **)D2D_PICK(c->dma_owner, c->dry_owner);
    uint32_t *const seq = (uint32_t *)D2D_PICK(c->dma_seq, c->dry_seq);
    const dma_command_t *q = c->dma_queue, *const end = q + n;
    c->dma_queued = n & ~on;
    do {
        const uint32_t tid = *port & (DMA_COUNTERS - 1u); /* reading CMD allocates a counter */
        d2d_dma_job_t *const job = q->job;
        owner[tid] = job;
        seq[tid] = q->seq;
        *(uint32_t *)D2D_PICK(&job->state, &c->dry_state) = JOB_ISSUED + tid;
        *port = q->cmd;
        *port = q->l1;
        *port = q->l2;
        if (q->w2d != 0)
            *port = q->w2d;
    } while (++q != end);
#undef D2D_PICK
}

void d2d_dma_kick(void)
{
    d2d_dma_kick_when(1);
}

/* call: bit 0 = EXT2LOC (L2 -> L1), bit 1 = 2D (rows of chunk bytes, stride apart in L2).
 * Queued for the next kick, except a 2D transfer of rows too far apart for mchan's 2D fields,
 * which starts at once (its rows are pushed one by one). */
static void __attribute__((noinline)) dma_issue(d2d_dma_job_t *job, uint32_t l1, uint32_t l2, uint32_t call,
                                                uint32_t rows, uint32_t chunk, uint32_t stride)
{
    const uint32_t ext2loc = call & 1u, is_2d = call & 2u;
    if (job->state - JOB_ISSUED <= DMA_COUNTERS || rows * chunk - 1u >= D2D_DMA_MAX_BYTES ||
        (is_2d && ((!ext2loc && chunk > stride) || stride > D2D_DMA_MAX_BYTES)))
        dma_refuse(job, call, rows, chunk, stride);
    if (is_2d && stride > DMA_2D_STRIDE_MAX) {
        d2d_dma_kick(); /* keep the issue order */
        counter_take(job);
        dma_push_rows(l1, l2, ext2loc, rows, chunk, stride);
        return;
    }
    if (CTRL->dma_busy == DMA_COUNTERS) { /* queued jobs hold counters too: start them first */
        d2d_dma_kick();
        dma_free_oldest();
    }
    const uint32_t cmd = rows * chunk | (ext2loc << 16) | (1u << 17) | (is_2d << 17);
    uint32_t k = CTRL->dma_queued++;
    for (; k > 0 && (CTRL->dma_queue[k - 1].cmd & 0xffffu) > (cmd & 0xffffu); k--)
        CTRL->dma_queue[k] = CTRL->dma_queue[k - 1];
    dma_command_t *q = &CTRL->dma_queue[k];
    q->job = job;
    q->cmd = cmd;
    q->l1 = l1;
    q->l2 = l2;
    q->w2d = is_2d ? (stride << 16) | chunk : 0u;
    q->seq = CTRL->dma_next_seq++;
    CTRL->dma_busy++;
    job->state = JOB_QUEUED;
}

void d2d_dma_l2_to_l1_async(d2d_dma_job_t *job, void *l1, const void *l2, uint32_t bytes)
{
    dma_issue(job, (uint32_t)(uintptr_t)l1, (uint32_t)(uintptr_t)l2, 1u, 1u, bytes, bytes);
}

void d2d_dma_l1_to_l2_async(d2d_dma_job_t *job, void *l2, const void *l1, uint32_t bytes)
{
    dma_issue(job, (uint32_t)(uintptr_t)l1, (uint32_t)(uintptr_t)l2, 0u, 1u, bytes, bytes);
}

void d2d_dma_l2_to_l1_2d_async(d2d_dma_job_t *job, void *l1, const void *l2, uint32_t count, uint32_t chunk,
                               uint32_t l2_stride)
{
    dma_issue(job, (uint32_t)(uintptr_t)l1, (uint32_t)(uintptr_t)l2, 3u, count, chunk, l2_stride);
}

void d2d_dma_l1_to_l2_2d_async(d2d_dma_job_t *job, void *l2, const void *l1, uint32_t count, uint32_t chunk,
                               uint32_t l2_stride)
{
    dma_issue(job, (uint32_t)(uintptr_t)l1, (uint32_t)(uintptr_t)l2, 2u, count, chunk, l2_stride);
}

void d2d_dma_wait(d2d_dma_job_t *job)
{
    if (job->state == JOB_QUEUED)
        d2d_dma_kick();
    if (job->state == JOB_DONE_EARLY) {
        job->state = JOB_DONE;
        return;
    }
    if (job->state < JOB_ISSUED || job->state >= JOB_ISSUED + DMA_COUNTERS)
        fail("d2d_dma_wait: job %p was not issued", (void *)job);
    counter_wait_free(job->state - JOB_ISSUED);
    job->state = JOB_DONE;
}

uint32_t d2d_gvsoc_dma_forced_waits(void)
{
    return CTRL->dma_forced;
}

/* ---- team ------------------------------------------------------------------------------ */

void d2d_team_fork(int n_cores, void (*fn)(void *arg), void *arg)
{
    l1_ctrl_t *c = CTRL;
    if (n_cores < 1 || n_cores > D2D_CORES)
        fail("d2d_team_fork(%d): n_cores outside 1..%d (cores started)", n_cores, D2D_CORES);
    if (CTRL->in_fork)
        fail("d2d_team_fork(%d): nested fork", n_cores);
    CTRL->in_fork = 1;
    c->fn = fn;
    c->arg = arg;
    c->n_cores = n_cores;
    for (int i = 0; i < D2D_MAX_CORES; i++)
        c->bar[i] = 0;
    __asm__ volatile("" ::: "memory");
    uint32_t g = c->gen + 1u;
    c->gen = g; /* releases the workers */
    run_share(0);
    for (int i = 1; i < D2D_CORES; i++)
        while (c->done[i] != g)
            ;
    __asm__ volatile("" ::: "memory");
    c->n_cores = 1;
    CTRL->in_fork = 0;
}

int d2d_core_id(void)
{
    return (int)(hartid() & 0x1fu);
}

int d2d_n_cores(void)
{
    return CTRL->in_fork || d2d_core_id() != 0 ? CTRL->n_cores : 1;
}

void d2d_barrier(void)
{
    l1_ctrl_t *c = CTRL;
    int me = d2d_core_id(), n = c->n_cores;
    uint32_t mine = c->bar[me] + 1u;
    c->bar[me] = mine;
    for (int i = 0; i < n; i++)
        while ((int32_t)(c->bar[i] - mine) < 0)
            ;
}

/* ---- counters -------------------------------------------------------------------------- */

uint32_t d2d_perf_read(void)
{
    return PCCR(0);
}

uint32_t d2d_perf_dma(void)
{
    return CTRL->dma_wait_cycles;
}

d2d_gvsoc_core_perf_t d2d_gvsoc_core_perf(int core)
{
    return CTRL->perf[core];
}

void d2d_gvsoc_core_perf_reset(void)
{
    for (int i = 0; i < D2D_MAX_CORES; i++) {
        CTRL->perf[i].cycles = 0;
        CTRL->perf[i].instr = 0;
        CTRL->perf[i].ld_stall = 0;
    }
}

uint32_t d2d_gvsoc_stack_used(int core)
{
    const uint32_t *p = (const uint32_t *)STACK_BOTTOM(core);
    while (p < (const uint32_t *)STACK_TOP(core) && *p == STACK_PAINT)
        p++;
    return (uint32_t)((const uint8_t *)STACK_TOP(core) - (const uint8_t *)p);
}

uint32_t d2d_gvsoc_stack_bytes(int core)
{
    return STACK_TOP(core) - STACK_BOTTOM(core);
}
