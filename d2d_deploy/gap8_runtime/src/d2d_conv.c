/* d2d_conv.c -- general and pointwise convolution (ir.py conv; layouts: d2d_kernels.h).
 *
 * Direct convolution, no im2col copy: a window row of an HWC tile is kw*in_c contiguous
 * bytes and matches a contiguous run of the [kh][kw][in_c] weight row, so the inner loop reads
 * both in place, for 4 output channels x 3 output pixels at a time (7 loads feed 12
 * multiply-accumulates). A window clipped by the padding is still a set of contiguous row
 * segments, only shorter and fewer: every output pixel is classified by its clipped window,
 * and pixels of the same class (the interior, the top row, the left column, ...) are blocked
 * together, three at a time, through the same inner loop. The work is shared out as
 * (3-pixel block, 4-channel group) items. With D2D_USE_XPULP a block's unclipped window is one
 * asm block of nested hardware loops (D2D_HWLOOP_CONV4X3 in d2d_xpulp.h), and an interior
 * with in_c and out_c multiples of 4 goes in 4-pixel blocks along each output row through one
 * assembly routine per block run, requantization and stores included (conv_interior_4x4,
 * D2D_CONV4X4_DEFINE). Each core does its border pixels first, then its interior; core 0
 * starts the tile's transfers (d2d_dma_kick) from the interior, where the code is in the
 * icache: after its first block on the 3-pixel path, a third into its share on the 4x4 path
 * (conv_interior_4x4).
 */
#include <string.h>

#include "d2d_kernels_internal.h"

#if defined(__GNUC__) && !defined(__clang__)
/* GCC's pre-allocation scheduler hoists the unrolled loads and then spills the accumulators
 * (+40% instructions in the RV32 inner loop): allocate registers before scheduling. */
#pragma GCC optimize("no-schedule-insns")
#endif

/* The code every core runs at every tile of a conv in one section: the 4x4 routines
 * (D2D_CONV4X4_DEFINE, d2d_xpulp.h), groups_* (the blocks of the border and 3-pixel paths),
 * conv_general and its entry points. Contiguous, it takes each icache set once or twice, so
 * the cores' other code evicts less of it, and the layout of the rest of the program moves it
 * less: with conv_general outside it, one build measured the FCNN's conv2 at 343 k cycles
 * against 303 k (GVSoC gap8_revc, bench/bench_gvsoc.py; the same instructions). */
#if defined(__GNUC__) && defined(__riscv)
#define D2D_CONV_HOT __attribute__((section(".text.d2d_conv_hot")))
#else
#define D2D_CONV_HOT
#endif

/* The shape of one class of (possibly clipped) windows. */
typedef struct {
    int32_t K;      /* weight row stride: kh * kw * in_c */
    int32_t seg;    /* bytes of one window-row segment (valid columns x in_c), >= 1 */
    int32_t x_jump; /* input bytes from the end of a segment to the start of the next */
    int32_t w_jump; /* weight bytes likewise (non-zero when the columns are clipped) */
    int32_t w_span; /* weight bytes from the first segment's start to the last one's end */
    int32_t rows;   /* segments (window rows) */
    int32_t out_c;
} d2d_window_t;

/* One multiply-accumulate step at offset i: 3 activations x 4 weights. */
#define D2D_STEP_4X3(i)                                                                 \
    do {                                                                                \
        const int32_t xa = d2d_ld(x0, (i), sgn), xb = d2d_ld(x1, (i), sgn);             \
        const int32_t xc = d2d_ld(x2, (i), sgn);                                        \
        int32_t wv = w0[i];                                                             \
        a00 += wv * xa; a01 += wv * xb; a02 += wv * xc;                                 \
        wv = w1[i];                                                                     \
        a10 += wv * xa; a11 += wv * xb; a12 += wv * xc;                                 \
        wv = w2[i];                                                                     \
        a20 += wv * xa; a21 += wv * xb; a22 += wv * xc;                                 \
        wv = w3[i];                                                                     \
        a30 += wv * xa; a31 += wv * xb; a32 += wv * xc;                                 \
    } while (0)

#define D2D_BUMP_4X3(n)                                                                 \
    do {                                                                                \
        x0 += (n); x1 += (n); x2 += (n);                                                \
        w0 += (n); w1 += (n); w2 += (n); w3 += (n);                                     \
    } while (0)

/* At the end of a segment (x0 == seg_end): leave when the window is done, else move all
 * pointers to the next segment. */
#define D2D_NEXT_SEGMENT()                                                              \
    if (x0 == seg_end) {                                                                \
        if (w0 == w0_end)                                                               \
            break;                                                                      \
        x0 += xj; x1 += xj; x2 += xj;                                                   \
        if (wj != 0) {                                                                  \
            w0 += wj; w1 += wj; w2 += wj; w3 += wj;                                     \
        }                                                                               \
        seg_end = x0 + seg;                                                             \
    }

/* A sequence of output pixels of one window class, 3 at a time through the inner loop:
 * either listed (x_list / o_list, n <= 3: a border class's pending pixels) or walked
 * row-major through a rectangle of `cols` columns starting at column `col` (the interior:
 * one contiguous run per core, crossing row ends, so only the last block is partial). Each
 * block computes output channels [c_lo, c_hi), except that the first block starts at c_first
 * and the last one stops at c_last (a core's share of (block, channel group) work items);
 * all of them multiples of 4 or out_c. */
typedef struct {
    int32_t n;
    int32_t c_lo, c_hi, c_first, c_last;
    const uint8_t *const *x_list; /* NULL for a rectangle walk */
    uint8_t *const *o_list;
    const uint8_t *x; /* rectangle: first pixel's first input byte and output */
    uint8_t *o;
    int32_t col, cols;
    int32_t x_step, o_step; /* to the next pixel of a row */
    int32_t x_row, o_row;   /* from a row's first pixel to the next row's first pixel */
    int32_t kick;           /* 1: start the tile's transfers (d2d_dma_kick) after the first
                               block, once the block code is in the icache (core 0) */
} d2d_pixel_run_t;

/* Next pixel of a rectangle walk into (X, O); the walk advances only while pixels remain,
 * so no pointer ever moves past the tile. */
#define D2D_TAKE_PIXEL(X, O)                                                            \
    do {                                                                                \
        X = x; O = o;                                                                   \
        if (--untaken > 0) {                                                            \
            if (++col == cols) {                                                        \
                col = 0; xr += x_row; or_ += o_row; x = xr; o = or_;                    \
            } else {                                                                    \
                x += x_step; o += o_step;                                               \
            }                                                                           \
        }                                                                               \
    } while (0)

#ifdef D2D_USE_XPULP
/* What the Xpulp block of whole window rows needs besides pointers (one per run). */
typedef struct {
    int32_t K, rows, words, xj; /* weight row bytes; window rows; words per row; x jump (bytes) */
    const int32_t *kappa, *lambda;
    int32_t shift, lo, hi;
} d2d_block_consts_t;

/* Output channels [c, c_stop) (c and c_stop multiples of 4) of the 3 pixels at x0..x2 (window
 * starts, 4-byte aligned, windows unclipped) into o0..o2, 4 channels at a time through
 * D2D_HWLOOP_CONV4X3, requantized 3 outputs at a time (D2D_MUL_ADD_SRA3). Instantiated in
 * groups_* (one listed block) and blocks_* (a whole interior run), functions of their own, so
 * the loop keeps its values in registers instead of sharing them with conv_run_4x3's. */
D2D_INLINE void conv_groups_xpulp(const uint8_t *x0, const uint8_t *x1, const uint8_t *x2, uint8_t *o0,
                                  uint8_t *o1, uint8_t *o2, const int8_t *w, int32_t c, int32_t c_stop,
                                  const d2d_block_consts_t *bc, int sgn, int lo0)
{
    const int32_t K = bc->K, rows = bc->rows, words = bc->words, xj = bc->xj;
    const int32_t shift = bc->shift, lo = lo0 ? 0 : bc->lo, hi = bc->hi;
    const int32_t *kp = bc->kappa + c, *lp = bc->lambda + c;
    const int8_t *w0 = w + c * K;
    o0 += c; o1 += c; o2 += c;
    for (; c < c_stop; c += 4) {
        int32_t a00, a01, a02, a10, a11, a12, a20, a21, a22, a30, a31, a32;
        D2D_HWLOOP_CONV4X3(rows, words, xj, sgn, x0, x1, x2, w0, w0 + K, w0 + 2 * K, w0 + 3 * K,
                           a00, a01, a02, a10, a11, a12, a20, a21, a22, a30, a31, a32);
#define D2D_RQ3(j, A, B, C)                                                             \
        do {                                                                            \
            const int32_t k_ = kp[j], l_ = lp[j];                                       \
            int32_t t0_ = A, t1_ = B, t2_ = C;                                          \
            D2D_MUL_ADD_SRA3(t0_, t1_, t2_, k_, l_, shift);                             \
            o0[j] = (uint8_t)(lo0 ? d2d_clipu_r(t0_, hi) : d2d_clip(t0_, lo, hi));      \
            o1[j] = (uint8_t)(lo0 ? d2d_clipu_r(t1_, hi) : d2d_clip(t1_, lo, hi));      \
            o2[j] = (uint8_t)(lo0 ? d2d_clipu_r(t2_, hi) : d2d_clip(t2_, lo, hi));      \
        } while (0)
        D2D_RQ3(0, a00, a01, a02);
        D2D_RQ3(1, a10, a11, a12);
        D2D_RQ3(2, a20, a21, a22);
        D2D_RQ3(3, a30, a31, a32);
#undef D2D_RQ3
        w0 += 4 * K; kp += 4; lp += 4;
        o0 += 4; o1 += 4; o2 += 4;
    }
}

/* All blocks of a rectangle-walk run (run->x_list == 0) whose pixels and jumps are 4-byte
 * aligned and whose out_c is a multiple of 4: the pixel walk of conv_run_4x3 and
 * conv_groups_xpulp per block, in one function, so the walk's state stays in registers and the
 * register saves are paid once per run. */
D2D_INLINE void conv_blocks_xpulp(const d2d_pixel_run_t *run, const int8_t *w, const d2d_block_consts_t *bc,
                                  int sgn, int lo0)
{
    const int32_t cols = run->cols, x_step = run->x_step, o_step = run->o_step;
    const int32_t x_row = run->x_row, o_row = run->o_row, c_lo = run->c_lo, c_hi = run->c_hi;
    const uint8_t *x = run->x, *xr = run->x - run->col * x_step;
    uint8_t *o = run->o, *or_ = run->o - run->col * o_step;
    int32_t col = run->col, untaken = run->n;
    for (int32_t left = run->n; left > 0; left -= 3) {
        const int32_t c_begin = left == run->n ? run->c_first : c_lo;
        const int32_t c_stop = left <= 3 ? run->c_last : c_hi;
        const uint8_t *p0x, *p1x, *p2x;
        uint8_t *p0o, *p1o, *p2o;
        D2D_TAKE_PIXEL(p0x, p0o);
        if (left > 1) D2D_TAKE_PIXEL(p1x, p1o); else { p1x = p0x; p1o = p0o; }
        if (left > 2) D2D_TAKE_PIXEL(p2x, p2o); else { p2x = p1x; p2o = p1o; }
        conv_groups_xpulp(p0x, p1x, p2x, p0o, p1o, p2o, w, c_begin, c_stop, bc, sgn, lo0);
        if (run->kick && left == run->n)
            d2d_dma_kick();
    }
}

#define D2D_BLOCKS_ARGS const d2d_pixel_run_t *run, const int8_t *w, const d2d_block_consts_t *bc
D2D_NOINLINE void blocks_u8_lo0(D2D_BLOCKS_ARGS) { conv_blocks_xpulp(run, w, bc, 0, 1); }
D2D_NOINLINE void blocks_u8(D2D_BLOCKS_ARGS) { conv_blocks_xpulp(run, w, bc, 0, 0); }
D2D_NOINLINE void blocks_s8_lo0(D2D_BLOCKS_ARGS) { conv_blocks_xpulp(run, w, bc, 1, 1); }
D2D_NOINLINE void blocks_s8(D2D_BLOCKS_ARGS) { conv_blocks_xpulp(run, w, bc, 1, 0); }

/* The last channel group, c .. c + 2, of a conv whose out_c % 4 == 3 (the FCNN's 3-channel head),
 * for the first n pixels of a rectangle-walk run (pixels and jumps 4-byte aligned, windows
 * unclipped): 4 pixels at a time through D2D_HWLOOP_CONV3X4, so no weight row is computed twice
 * and the outputs are stored directly (no part[] buffer); a partial last block repeats its last
 * pixel (same result to the same bytes). Kicks the tile's transfers after its first block, as
 * blocks_* does (run->kick). */
D2D_INLINE void conv_tail3_xpulp(const d2d_pixel_run_t *run, int32_t n, int32_t c, const int8_t *w,
                                 const d2d_block_consts_t *bc, int sgn, int lo0)
{
    const int32_t cols = run->cols, x_step = run->x_step, o_step = run->o_step;
    const int32_t x_row = run->x_row, o_row = run->o_row;
    const int32_t K = bc->K, rows = bc->rows, words = bc->words, xj = bc->xj;
    const int32_t shift = bc->shift, lo = lo0 ? 0 : bc->lo, hi = bc->hi;
    const int32_t *const kp = bc->kappa + c, *const lp = bc->lambda + c;
    const int8_t *const w0 = w + c * K;
    const uint8_t *x = run->x, *xr = run->x - run->col * x_step;
    uint8_t *o = run->o + c, *or_ = run->o + c - run->col * o_step;
    int32_t col = run->col, untaken = n;
    for (int32_t left = n; left > 0; left -= 4) {
        const uint8_t *p0x, *p1x, *p2x, *p3x;
        uint8_t *p0o, *p1o, *p2o, *p3o;
        int32_t a00, a01, a02, a03, a10, a11, a12, a13, a20, a21, a22, a23;
        if (left > 4 && col + 4 < cols) { /* the block and the next pixel in this row: no row end */
            p0x = x; p1x = x + x_step; p2x = p1x + x_step; p3x = p2x + x_step;
            p0o = o; p1o = o + o_step; p2o = p1o + o_step; p3o = p2o + o_step;
            x = p3x + x_step; o = p3o + o_step; col += 4; untaken -= 4;
        } else {
            D2D_TAKE_PIXEL(p0x, p0o);
            if (left > 1) D2D_TAKE_PIXEL(p1x, p1o); else { p1x = p0x; p1o = p0o; }
            if (left > 2) D2D_TAKE_PIXEL(p2x, p2o); else { p2x = p1x; p2o = p1o; }
            if (left > 3) D2D_TAKE_PIXEL(p3x, p3o); else { p3x = p2x; p3o = p2o; }
        }
        D2D_HWLOOP_CONV3X4(rows, words, xj, sgn, p0x, p1x, p2x, p3x, w0, w0 + K, w0 + 2 * K,
                           a00, a01, a02, a03, a10, a11, a12, a13, a20, a21, a22, a23);
#define D2D_RQ4(j, A, B, C, D)                                                          \
        do {                                                                            \
            const int32_t k_ = kp[j], l_ = lp[j];                                       \
            int32_t t0_ = A, t1_ = B, t2_ = C, t3_ = d2d_add_sra(k_ * (D), l_, shift);  \
            D2D_MUL_ADD_SRA3(t0_, t1_, t2_, k_, l_, shift);                             \
            p0o[j] = (uint8_t)(lo0 ? d2d_clipu_r(t0_, hi) : d2d_clip(t0_, lo, hi));     \
            p1o[j] = (uint8_t)(lo0 ? d2d_clipu_r(t1_, hi) : d2d_clip(t1_, lo, hi));     \
            p2o[j] = (uint8_t)(lo0 ? d2d_clipu_r(t2_, hi) : d2d_clip(t2_, lo, hi));     \
            p3o[j] = (uint8_t)(lo0 ? d2d_clipu_r(t3_, hi) : d2d_clip(t3_, lo, hi));     \
        } while (0)
        D2D_RQ4(0, a00, a01, a02, a03);
        D2D_RQ4(1, a10, a11, a12, a13);
        D2D_RQ4(2, a20, a21, a22, a23);
#undef D2D_RQ4
        if (run->kick && left == n) /* (a no-op when the full groups' blocks kicked already) */
            d2d_dma_kick();
    }
}

#define D2D_TAIL3_ARGS const d2d_pixel_run_t *run, int32_t n, int32_t c, const int8_t *w, const d2d_block_consts_t *bc
D2D_NOINLINE void tail3_u8_lo0(D2D_TAIL3_ARGS) { conv_tail3_xpulp(run, n, c, w, bc, 0, 1); }
D2D_NOINLINE void tail3_u8(D2D_TAIL3_ARGS) { conv_tail3_xpulp(run, n, c, w, bc, 0, 0); }
D2D_NOINLINE void tail3_s8_lo0(D2D_TAIL3_ARGS) { conv_tail3_xpulp(run, n, c, w, bc, 1, 1); }
D2D_NOINLINE void tail3_s8(D2D_TAIL3_ARGS) { conv_tail3_xpulp(run, n, c, w, bc, 1, 0); }

#define D2D_GROUPS_ARGS                                                                 \
    const uint8_t *x0, const uint8_t *x1, const uint8_t *x2, uint8_t *o0, uint8_t *o1, uint8_t *o2, \
        const int8_t *w, int32_t c, int32_t c_stop, const d2d_block_consts_t *bc
D2D_CONV_HOT D2D_NOINLINE void groups_u8_lo0(D2D_GROUPS_ARGS) { conv_groups_xpulp(x0, x1, x2, o0, o1, o2, w, c, c_stop, bc, 0, 1); }
D2D_CONV_HOT D2D_NOINLINE void groups_u8(D2D_GROUPS_ARGS) { conv_groups_xpulp(x0, x1, x2, o0, o1, o2, w, c, c_stop, bc, 0, 0); }
D2D_CONV_HOT D2D_NOINLINE void groups_s8_lo0(D2D_GROUPS_ARGS) { conv_groups_xpulp(x0, x1, x2, o0, o1, o2, w, c, c_stop, bc, 1, 1); }
D2D_CONV_HOT D2D_NOINLINE void groups_s8(D2D_GROUPS_ARGS) { conv_groups_xpulp(x0, x1, x2, o0, o1, o2, w, c, c_stop, bc, 1, 0); }

/* 4-channel x 4-pixel blocks of the general conv (d2d_xpulp.h), one per input type and clamp. */
D2D_CONV4X4_DEFINE(d2d_conv4x4_u8_lo0, 0, 1)
D2D_CONV4X4_DEFINE(d2d_conv4x4_u8, 0, 0)
D2D_CONV4X4_DEFINE(d2d_conv4x4_s8_lo0, 1, 1)
D2D_CONV4X4_DEFINE(d2d_conv4x4_s8, 1, 0)

/* The interior rectangle [oh_lo, oh_hi) x [ow_lo, ow_hi) (unclipped windows) in blocks of 4
 * pixels of one output row through the d2d_conv4x4_* functions (one call per run of blocks in
 * a row). A row whose width is not a multiple of 4 ends in one more block, on its last 4
 * pixels: it overlaps the block before by 1..3 pixels, which get the same bytes twice (so no
 * 3-pixel code runs in the interior). The work items, (block, group of 4 output channels) in
 * row-major block order, are dealt out to the cores in contiguous, equal (+-1) runs, as in
 * conv_general. Core 0 starts the tile's transfers once a third of its items are done
 * (d2d_dma_kick_when at every step, so the kick's code is in the icache): by then every
 * core runs code that is in the icache, and two thirds of a share outlast the transfers
 * (GVSoC gap8_revc, bench_gvsoc.py: the FCNN's conv2 took 394 k cycles so, against 398 k and
 * 398 k with the kick after a half and after a quarter, 442 k with the old kick at the end of
 * core 0's share). Needs in_c and out_c multiples of 4, word-aligned buffers and rows of at
 * least 4 pixels; returns 0 (nothing done) otherwise. */
static int conv_interior_4x4(const d2d_tile_geom_t *g, const uint8_t *in, const int8_t *w,
                             const d2d_requant_t *rq, uint8_t *out, int core_id, int n_cores, int sgn,
                             int32_t oh_lo, int32_t oh_hi, int32_t ow_lo, int32_t ow_hi)
{
    const int32_t in_w = g->in_w, in_c = g->in_c, out_w = g->out_w, out_c = g->out_c;
    const int32_t kh = g->kh, kw = g->kw, cols = ow_hi - ow_lo, lo0 = rq->lo == 0;
    const int32_t groups = out_c / 4, full = cols / 4, per_row = full + (cols % 4 != 0);
    const int32_t x_step = g->sw * in_c, x_row = g->sh * in_w * in_c, o_row = out_w * out_c;
    int32_t i, i1, gi, j, kick_at;
    int kick_pending = core_id == 0;
    const uint8_t *xr;
    uint8_t *or_;
    d2d_conv4x4_t p;
    void (*fn)(d2d_conv4x4_t *);
    if (cols < 4 || in_c % 4 != 0 || out_c % 4 != 0 || (((uintptr_t)in | (uintptr_t)out | (uintptr_t)w) & 3u) != 0)
        return 0;
    d2d_split((oh_hi - oh_lo) * per_row * groups, core_id, n_cores, &i, &i1);
    if (i1 <= i)
        return 1;
    kick_at = i1 - (i1 - i) * 2 / 3; /* the item before which core 0 kicks */
    p.K = kh * kw * in_c;
    p.x_step = x_step;
    p.x_back = 4 - 3 * x_step;
    p.w_back = 4 - 3 * p.K;
    p.words = kw * in_c / 4;
    p.rows = kh;
    p.words_m1 = p.words - 1;
    p.rows_m1 = kh - 1;
    p.x_jump = (in_w - kw) * in_c;
    p.x_rewind = -kh * in_w * in_c;
    p.w_next = 3 * p.K;
    p.o_step = out_c;
    p.o_back = 4 - 3 * out_c;
    p.shift = rq->shift;
    p.lo = rq->lo;
    p.hi = rq->hi;
    p.groups_full = groups;
    p.x_next = 4 * x_step;
    p.o_next = 3 * out_c;
    p.w0 = w;
    p.kappa0 = rq->kappa;
    p.lambda0 = rq->lambda;
    fn = sgn ? (lo0 ? d2d_conv4x4_s8_lo0 : d2d_conv4x4_s8) : (lo0 ? d2d_conv4x4_u8_lo0 : d2d_conv4x4_u8);
    {
        const int32_t b = d2d_div_nonneg(i, groups), r = b / per_row;
        gi = i - b * groups;
        j = b % per_row;
        xr = in + ((oh_lo + r) * g->sh - g->pad_top) * in_w * in_c + (ow_lo * g->sw - g->pad_left) * in_c;
        or_ = out + ((oh_lo + r) * out_w + ow_lo) * out_c;
    }
    while (i < i1) {
        const int32_t left = i1 - i, first = groups - gi < left ? groups - gi : left;
        int32_t col, more = 0, rest = 0;
        if (kick_pending) {
            const int now = i >= kick_at;
            d2d_dma_kick_when(now);
            kick_pending = !now;
        }
        if (j < full) {
            /* the first block's groups from gi, then whole blocks of this row, then a last
             * block's first groups; on core 0 not past kick_at before the kick */
            more = d2d_div_nonneg(left - first, groups);
            if (more > full - 1 - j)
                more = full - 1 - j;
            rest = left - first - more * groups;
            if (rest > groups || j + more + 1 >= full)
                rest = 0;
            if (kick_pending && i + first + more * groups + rest > kick_at) {
                const int32_t upto = (kick_at - i - first) / groups;
                more = upto < 0 ? 0 : upto < more ? upto : more;
                rest = 0;
            }
            col = 4 * j;
        } else {
            col = cols - 4; /* the row's overlapping last block */
        }
        p.x = xr + col * x_step;
        p.o = or_ + col * out_c + 4 * gi;
        p.w = w + 4 * gi * p.K;
        p.kappa = rq->kappa + 4 * gi;
        p.lambda = rq->lambda + 4 * gi;
        p.groups = first;
        p.blocks = 1 + more + (rest > 0);
        p.groups_last = rest > 0 ? rest : groups;
        fn(&p);
        i += first + more * groups + rest;
        j += 1 + more + (rest > 0);
        gi = 0;
        if (j == per_row) {
            j = 0;
            xr += x_row;
            or_ += o_row;
        }
    }
    return 1;
}
#endif

/* The requantization of one accumulator in conv_run_4x3 (Xpulp: p.addN and the clip). */
#ifdef D2D_USE_XPULP
#define D2D_CONV_REQUANT(acc, k, l) d2d_requant_clip((acc), (k), (l), shift, lo, hi, lo0)
#else
#define D2D_CONV_REQUANT(acc, k, l) d2d_requant((acc), (k), (l), shift, lo, hi)
#endif

/* Output channels (see d2d_pixel_run_t) of the run's pixels. A partial last block repeats
 * its last pixel (same result to the same bytes); a last channel group of out_c % 4 repeats its last weight row
 * and stores through a buffer. The inner loop runs in chunks of ch bytes (8, 4 or 1,
 * dividing seg). w: the weights at the class's first segment. lo0: rq->lo is 0 (ReLU), which
 * saves one instruction per output clamp. */
D2D_INLINE void conv_run_4x3(const d2d_window_t *win, const d2d_pixel_run_t *run, const int8_t *w,
                             const d2d_requant_t *rq, int sgn, int32_t ch, int lo0)
{
    const int32_t K = win->K, seg = win->seg, xj = win->x_jump, wj = win->w_jump;
    const int32_t w_span = win->w_span, out_c = win->out_c;
    const int32_t cols = run->cols, x_step = run->x_step, o_step = run->o_step;
    const int32_t x_row = run->x_row, o_row = run->o_row;
    /* rectangle walk state: current pixel, and its row's first pixel (xr, or_) */
    const uint8_t *x = run->x, *xr = run->x_list ? run->x : run->x - run->col * x_step;
    uint8_t *o = run->o, *or_ = run->x_list ? run->o : run->o - run->col * o_step;
    int32_t col = run->col, untaken = run->n;
#ifdef D2D_USE_XPULP
    /* unclipped window rows, word-aligned weight rows and jumps: a whole aligned interior run
     * goes through blocks_*, else each block's full channel groups through groups_* (the
     * pixels' alignment checked per block) and the rest (out_c % 4) below */
    const int fast = ch >= 4 && wj == 0 && ((K | xj | (int32_t)(uintptr_t)w) & 3) == 0;
    void (*const groups)(D2D_GROUPS_ARGS) = sgn ? (lo0 ? groups_s8_lo0 : groups_s8) : (lo0 ? groups_u8_lo0 : groups_u8);
    d2d_block_consts_t bc;
    bc.K = K; bc.rows = win->rows; bc.words = seg >> 2; bc.xj = xj;
    bc.kappa = rq->kappa; bc.lambda = rq->lambda; bc.shift = rq->shift; bc.lo = rq->lo; bc.hi = rq->hi;
    if (fast && run->x_list == 0 && out_c % 4 == 0 && (((uintptr_t)run->x | (uintptr_t)x_step | (uintptr_t)x_row) & 3u) == 0) {
        (sgn ? (lo0 ? blocks_s8_lo0 : blocks_s8) : (lo0 ? blocks_u8_lo0 : blocks_u8))(run, w, &bc);
        return;
    }
    /* out_c % 4 == 3: the full groups as above, the last 3 channels through tail3_* for the
     * pixels whose last item is this core's: every block's but the run's last block's unless
     * the run ends with it (c_last == out_c) */
    if (fast && run->x_list == 0 && out_c % 4 == 3 && (((uintptr_t)run->x | (uintptr_t)x_step | (uintptr_t)x_row) & 3u) == 0) {
        const int32_t full = out_c - 3, n = run->n;
        if (full > 0) {
            d2d_pixel_run_t groups_run = *run;
            groups_run.c_hi = full;
            groups_run.c_last = run->c_last < full ? run->c_last : full;
            (sgn ? (lo0 ? blocks_s8_lo0 : blocks_s8) : (lo0 ? blocks_u8_lo0 : blocks_u8))(&groups_run, w, &bc);
        }
        (sgn ? (lo0 ? tail3_s8_lo0 : tail3_s8) : (lo0 ? tail3_u8_lo0 : tail3_u8))(
            run, run->c_last == out_c ? n : 3 * ((n + 2) / 3 - 1), full, w, &bc);
        return;
    }
#endif
    for (int32_t left = run->n; left > 0; left -= 3) {
        const int32_t c_begin = left == run->n ? run->c_first : run->c_lo;
        const int32_t c_stop = left <= 3 ? run->c_last : run->c_hi;
        const uint8_t *p0x, *p1x, *p2x;
        uint8_t *p0o, *p1o, *p2o;
        if (run->x_list != 0) {
            p0x = run->x_list[0]; p0o = run->o_list[0];
            p1x = left > 1 ? run->x_list[1] : p0x; p1o = left > 1 ? run->o_list[1] : p0o;
            p2x = left > 2 ? run->x_list[2] : p1x; p2o = left > 2 ? run->o_list[2] : p1o;
        } else {
            D2D_TAKE_PIXEL(p0x, p0o);
            if (left > 1) D2D_TAKE_PIXEL(p1x, p1o); else { p1x = p0x; p1o = p0o; }
            if (left > 2) D2D_TAKE_PIXEL(p2x, p2o); else { p2x = p1x; p2o = p1o; }
        }
        int32_t c = c_begin;
#ifdef D2D_USE_XPULP
        if (fast && (((uintptr_t)p0x | (uintptr_t)p1x | (uintptr_t)p2x) & 3u) == 0) {
            const int32_t full = c_stop - c_begin >= 4 ? c_begin + ((c_stop - c_begin) & ~3) : c_begin;
            if (full > c_begin)
                groups(p0x, p1x, p2x, p0o, p1o, p2o, w, c_begin, full, &bc);
            c = full;
        }
#endif
        for (; c < c_stop; c += 4) {
            const int32_t nc = out_c - c < 4 ? out_c - c : 4;
            const int8_t *w0 = w + c * K;
            const int8_t *w1 = nc > 1 ? w0 + K : w0, *w2 = nc > 2 ? w1 + K : w1, *w3 = nc > 3 ? w2 + K : w2;
            const int8_t *const w0_end = w0 + w_span;
            const uint8_t *x0 = p0x, *x1 = p1x, *x2 = p2x;
            const uint8_t *seg_end = x0 + seg;
            int32_t a00 = 0, a01 = 0, a02 = 0, a10 = 0, a11 = 0, a12 = 0;
            int32_t a20 = 0, a21 = 0, a22 = 0, a30 = 0, a31 = 0, a32 = 0;
#ifdef D2D_USE_XPULP
            if (ch >= 4 && (((uintptr_t)x0 | (uintptr_t)x1 | (uintptr_t)x2 | (uintptr_t)w0 | (uintptr_t)w1 |
                             (uintptr_t)w2 | (uintptr_t)w3 | (uintptr_t)xj | (uintptr_t)wj) & 3u) == 0) {
                if (wj == 0) { /* whole window rows: the hardware-loop block */
                    D2D_HWLOOP_CONV4X3(win->rows, seg >> 2, xj, sgn, x0, x1, x2, w0, w1, w2, w3,
                                       a00, a01, a02, a10, a11, a12, a20, a21, a22, a30, a31, a32);
                } else { /* clipped columns: p.lw post-increment, 7 loads + 12 dot products a word */
                    for (;;) {
                        do {
                            uint32_t xa, xb, xc, wv;
                            D2D_LW_POSTINC(xa, x0); D2D_LW_POSTINC(xb, x1); D2D_LW_POSTINC(xc, x2);
                            D2D_LW_POSTINC(wv, w0);
                            a00 = D2D_SDOT(a00, xa, wv); a01 = D2D_SDOT(a01, xb, wv); a02 = D2D_SDOT(a02, xc, wv);
                            D2D_LW_POSTINC(wv, w1);
                            a10 = D2D_SDOT(a10, xa, wv); a11 = D2D_SDOT(a11, xb, wv); a12 = D2D_SDOT(a12, xc, wv);
                            D2D_LW_POSTINC(wv, w2);
                            a20 = D2D_SDOT(a20, xa, wv); a21 = D2D_SDOT(a21, xb, wv); a22 = D2D_SDOT(a22, xc, wv);
                            D2D_LW_POSTINC(wv, w3);
                            a30 = D2D_SDOT(a30, xa, wv); a31 = D2D_SDOT(a31, xb, wv); a32 = D2D_SDOT(a32, xc, wv);
                        } while (x0 != seg_end);
                        D2D_NEXT_SEGMENT()
                    }
                }
            } else
#endif
            for (;;) {
                D2D_STEP_4X3(0);
                if (ch >= 4) {
                    D2D_STEP_4X3(1); D2D_STEP_4X3(2); D2D_STEP_4X3(3);
                }
                if (ch >= 8) {
                    D2D_STEP_4X3(4); D2D_STEP_4X3(5); D2D_STEP_4X3(6); D2D_STEP_4X3(7);
                }
                D2D_BUMP_4X3(ch);
                D2D_NEXT_SEGMENT()
            }
            {
                /* everything into locals before the first byte store (a uint8_t store may
                 * alias *run and *rq, which would force reloads after each one); each result is
                 * stored as soon as it is clamped (keeping it for later costs a zero-extend) */
                const int32_t shift = rq->shift, lo = lo0 ? 0 : rq->lo, hi = rq->hi;
                const int32_t *kp = rq->kappa + c, *lp = rq->lambda + c;
                const int32_t k0 = kp[0], l0 = lp[0];
                const int32_t k1 = nc > 1 ? kp[1] : k0, l1 = nc > 1 ? lp[1] : l0;
                const int32_t k2 = nc > 2 ? kp[2] : k1, l2 = nc > 2 ? lp[2] : l1;
                const int32_t k3 = nc > 3 ? kp[3] : k2, l3 = nc > 3 ? lp[3] : l2;
                uint8_t part[3][4];
                uint8_t *const o0 = nc == 4 ? p0o + c : part[0];
                uint8_t *const o1 = nc == 4 ? p1o + c : part[1];
                uint8_t *const o2 = nc == 4 ? p2o + c : part[2];
                o0[0] = (uint8_t)D2D_CONV_REQUANT(a00, k0, l0);
                o1[0] = (uint8_t)D2D_CONV_REQUANT(a01, k0, l0);
                o2[0] = (uint8_t)D2D_CONV_REQUANT(a02, k0, l0);
                o0[1] = (uint8_t)D2D_CONV_REQUANT(a10, k1, l1);
                o1[1] = (uint8_t)D2D_CONV_REQUANT(a11, k1, l1);
                o2[1] = (uint8_t)D2D_CONV_REQUANT(a12, k1, l1);
                o0[2] = (uint8_t)D2D_CONV_REQUANT(a20, k2, l2);
                o1[2] = (uint8_t)D2D_CONV_REQUANT(a21, k2, l2);
                o2[2] = (uint8_t)D2D_CONV_REQUANT(a22, k2, l2);
                o0[3] = (uint8_t)D2D_CONV_REQUANT(a30, k3, l3);
                o1[3] = (uint8_t)D2D_CONV_REQUANT(a31, k3, l3);
                o2[3] = (uint8_t)D2D_CONV_REQUANT(a32, k3, l3);
                if (nc < 4) {
                    for (int32_t j = 0; j < nc; j++) {
                        p0o[c + j] = part[0][j];
                        p1o[c + j] = part[1][j];
                        p2o[c + j] = part[2][j];
                    }
                }
            }
        }
        if (run->kick && left == run->n)
            d2d_dma_kick();
    }
}

/* Instances per input type and chunk (8 when seg % 8 == 0, else 4, else 1); chunk 8 also
 * with the clamp's lower bound fixed at 0. */
#define D2D_RUN_ARGS const d2d_window_t *win, const d2d_pixel_run_t *run, const int8_t *w, const d2d_requant_t *rq
D2D_NOINLINE void run_u8_ch8_lo0(D2D_RUN_ARGS) { conv_run_4x3(win, run, w, rq, 0, 8, 1); }
D2D_NOINLINE void run_u8_ch8(D2D_RUN_ARGS) { conv_run_4x3(win, run, w, rq, 0, 8, 0); }
D2D_NOINLINE void run_u8_ch4(D2D_RUN_ARGS) { conv_run_4x3(win, run, w, rq, 0, 4, 0); }
D2D_NOINLINE void run_u8_ch1(D2D_RUN_ARGS) { conv_run_4x3(win, run, w, rq, 0, 1, 0); }
D2D_NOINLINE void run_s8_ch8_lo0(D2D_RUN_ARGS) { conv_run_4x3(win, run, w, rq, 1, 8, 1); }
D2D_NOINLINE void run_s8_ch8(D2D_RUN_ARGS) { conv_run_4x3(win, run, w, rq, 1, 8, 0); }
D2D_NOINLINE void run_s8_ch4(D2D_RUN_ARGS) { conv_run_4x3(win, run, w, rq, 1, 4, 0); }
D2D_NOINLINE void run_s8_ch1(D2D_RUN_ARGS) { conv_run_4x3(win, run, w, rq, 1, 1, 0); }

/* The class of window rows [i0, i1) x columns [j0, j1) of the kernel: its shape and the run
 * function for it; returns the byte offset of its first segment in a weight row. */
static int32_t window_class(const d2d_tile_geom_t *g, int32_t i0, int32_t i1, int32_t j0, int32_t j1,
                            int sgn, int lo0, d2d_window_t *win, void (**fn)(D2D_RUN_ARGS))
{
    const int32_t in_c = g->in_c, kw = g->kw;
    win->K = (int32_t)g->kh * kw * in_c;
    win->seg = (j1 - j0) * in_c;
    win->x_jump = (int32_t)g->in_w * in_c - win->seg;
    win->w_jump = kw * in_c - win->seg;
    win->w_span = (i1 - i0 - 1) * kw * in_c + win->seg;
    win->rows = i1 - i0;
    win->out_c = g->out_c;
    *fn = win->seg % 8 == 0 ? (lo0 ? (sgn ? run_s8_ch8_lo0 : run_u8_ch8_lo0) : (sgn ? run_s8_ch8 : run_u8_ch8))
        : win->seg % 4 == 0 ? (sgn ? run_s8_ch4 : run_u8_ch4)
                            : (sgn ? run_s8_ch1 : run_u8_ch1);
    return (i0 * kw + j0) * in_c;
}

/* Border pixels waiting for a block, all of one clipped-window class. */
typedef struct {
    uint32_t key; /* i0 | i1 << 8 | j0 << 16 | j1 << 24 */
    int32_t n;    /* pixels held; 0 = free */
    const uint8_t *x[3];
    uint8_t *o[3];
} d2d_pending_t;

/* Border classes pending at once (top row, corners, left and right columns, bottom row
 * interleave in row-major order); a new class beyond that evicts slot 0. */
#define D2D_PENDING_SLOTS 4

typedef struct {
    const d2d_tile_geom_t *g;
    const int8_t *w;
    const d2d_requant_t *rq;
    int sgn;
    int32_t c_lo, c_hi; /* this core's output channels of every border pixel */
    d2d_pending_t slot[D2D_PENDING_SLOTS];
} d2d_border_t;

static void flush_slot(d2d_border_t *b, d2d_pending_t *sl)
{
    const uint32_t k = sl->key;
    d2d_window_t win;
    void (*fn)(D2D_RUN_ARGS);
    d2d_pixel_run_t run;
    const int32_t w_off = window_class(b->g, (int32_t)(k & 0xffu), (int32_t)((k >> 8) & 0xffu),
                                       (int32_t)((k >> 16) & 0xffu), (int32_t)(k >> 24), b->sgn,
                                       b->rq->lo == 0, &win, &fn);
    memset(&run, 0, sizeof run);
    run.n = sl->n;
    run.x_list = sl->x;
    run.o_list = sl->o;
    run.cols = 1;
    run.c_lo = run.c_first = b->c_lo;
    run.c_hi = run.c_last = b->c_hi;
    fn(&win, &run, b->w + w_off, b->rq);
    sl->n = 0;
}

/* A window entirely in the padding: acc = 0 (channels [c_lo, c_hi)). */
static void empty_window_pixel(const d2d_requant_t *rq, uint8_t *o, int32_t c_lo, int32_t c_hi)
{
    for (int32_t c = c_lo; c < c_hi; c++)
        o[c] = (uint8_t)d2d_requant(0, rq->kappa[c], rq->lambda[c], rq->shift, rq->lo, rq->hi);
}

/* Border output pixel (oh, ow): into the pending block of its class. */
static void push_border(d2d_border_t *b, const uint8_t *in, uint8_t *out, int32_t oh, int32_t ow)
{
    const d2d_tile_geom_t *g = b->g;
    const int32_t in_h = g->in_h, in_w = g->in_w, kh = g->kh, kw = g->kw;
    const int32_t r0 = oh * g->sh - g->pad_top, q0 = ow * g->sw - g->pad_left;
    const int32_t i0 = r0 < 0 ? -r0 : 0, i1 = in_h - r0 < kh ? in_h - r0 : kh;
    const int32_t j0 = q0 < 0 ? -q0 : 0, j1 = in_w - q0 < kw ? in_w - q0 : kw;
    uint8_t *const o = out + (oh * g->out_w + ow) * g->out_c;
    uint32_t key;
    d2d_pending_t *sl = 0;
    if (i0 >= i1 || j0 >= j1) {
        empty_window_pixel(b->rq, o, b->c_lo, b->c_hi);
        return;
    }
    key = (uint32_t)i0 | (uint32_t)i1 << 8 | (uint32_t)j0 << 16 | (uint32_t)j1 << 24;
    for (int32_t s = 0; s < D2D_PENDING_SLOTS && sl == 0; s++)
        if (b->slot[s].n > 0 && b->slot[s].key == key)
            sl = &b->slot[s];
    for (int32_t s = 0; s < D2D_PENDING_SLOTS && sl == 0; s++)
        if (b->slot[s].n == 0)
            sl = &b->slot[s];
    if (sl == 0) {
        sl = &b->slot[0];
        flush_slot(b, sl);
    }
    sl->key = key;
    sl->x[sl->n] = in + ((r0 + i0) * in_w + q0 + j0) * g->in_c;
    sl->o[sl->n] = o;
    if (++sl->n == 3)
        flush_slot(b, sl);
}

/* Border pixels of the output rectangle [oh0, oh1) x [ow0, ow1), walked row-major (or
 * column-major), numbered on from *index; pushes those numbered in [first, last). */
static void border_rect(d2d_border_t *b, const uint8_t *in, uint8_t *out, int32_t oh0, int32_t oh1,
                        int32_t ow0, int32_t ow1, int column_major, int32_t *index, int32_t first,
                        int32_t last)
{
    const int32_t rows = oh1 - oh0, cols = ow1 - ow0;
    for (int32_t k = 0; k < rows * cols; k++, (*index)++) {
        if (*index < first || *index >= last)
            continue;
        if (column_major)
            push_border(b, in, out, oh0 + k % rows, ow0 + k / rows);
        else
            push_border(b, in, out, oh0 + k / cols, ow0 + k % cols);
    }
}

/* This core's border pixels (windows clipped by the padding) of the tile whose interior is
 * [oh_lo, oh_hi) x [ow_lo, ow_hi), n_interior pixels. They are put in an order that keeps each
 * window class together -- the rows above the interior, the columns left of it (column by
 * column), the columns right of it, the rows below -- and shared as (pixel part, channel
 * groups): with at least as many channel groups as cores every core takes all border pixels
 * for its own groups, else the cores form groups x parts (parts = n_cores / groups) and each
 * takes its part's blocks of 3 for one group. */
static void conv_border(const d2d_tile_geom_t *g, const uint8_t *in, const int8_t *w, const d2d_requant_t *rq,
                        uint8_t *out, int core_id, int n_cores, int sgn, int32_t oh_lo, int32_t oh_hi,
                        int32_t ow_lo, int32_t ow_hi, int32_t n_interior)
{
    const int32_t out_h = g->out_h, out_w = g->out_w, out_c = g->out_c, groups = (out_c + 3) / 4;
    const int32_t n_border = out_h * out_w - n_interior;
    int32_t parts, g0, g1, b0 = 0, b1 = 0, first, last, index = 0;
    d2d_border_t b;
    if (n_border == 0) /* before the divisions below: a padded tile's or a pointwise conv's */
        return;
    parts = groups >= n_cores ? 1 : n_cores / groups;
    if (parts == 1) {
        d2d_split(groups, core_id, n_cores, &g0, &g1);
        b1 = (n_border + 2) / 3;
    } else {
        g0 = core_id / parts < groups ? core_id / parts : groups;
        g1 = g0 < groups ? g0 + 1 : groups;
        d2d_split((n_border + 2) / 3, core_id % parts, parts, &b0, &b1);
    }
    if (g1 <= g0 || b1 <= b0)
        return;
    first = 3 * b0;
    last = 3 * b1 < n_border ? 3 * b1 : n_border;
    b.g = g;
    b.w = w;
    b.rq = rq;
    b.sgn = sgn;
    b.c_lo = 4 * g0;
    b.c_hi = 4 * g1 < out_c ? 4 * g1 : out_c;
    for (int32_t s = 0; s < D2D_PENDING_SLOTS; s++)
        b.slot[s].n = 0;
    border_rect(&b, in, out, 0, oh_lo, 0, out_w, 0, &index, first, last);
    border_rect(&b, in, out, oh_lo, oh_hi, 0, ow_lo, 1, &index, first, last);
    border_rect(&b, in, out, oh_lo, oh_hi, ow_hi, out_w, 1, &index, first, last);
    border_rect(&b, in, out, oh_hi, out_h, 0, out_w, 0, &index, first, last);
    for (int32_t s = 0; s < D2D_PENDING_SLOTS; s++)
        if (b.slot[s].n > 0)
            flush_slot(&b, &b.slot[s]);
}

/* This core's share of the work: its border pixels first (conv_border), then the interior
 * output pixels (windows inside the tile), a rectangle. On the Xpulp path with in_c and out_c
 * multiples of 4 it goes in 4x4 blocks (conv_interior_4x4); else it is walked row-major in
 * blocks of 3 (only the very last block of the tile is partial), its work items, (block, group
 * of 4 output channels) in block-major order, dealt out to the cores in contiguous, equal
 * (+-1) runs, so a layer of few pixels but many channels still keeps every core busy. The
 * borders go first so that their cold code (2.9 KB) runs before the tile's transfers start
 * (from the interior loop on core 0), not beside them; a core 0 that did not kick there kicks
 * at the end. */
D2D_CONV_HOT static void conv_general(const d2d_tile_geom_t *g, const uint8_t *in, const int8_t *w,
                                      const d2d_requant_t *rq, uint8_t *out, int core_id, int n_cores, int sgn)
{
    const int32_t in_h = g->in_h, in_w = g->in_w, in_c = g->in_c, out_w = g->out_w, out_c = g->out_c;
    const int32_t kh = g->kh, kw = g->kw, sh = g->sh, sw = g->sw, pt = g->pad_top, pl = g->pad_left;
    const int32_t groups = (out_c + 3) / 4;
    /* interior rectangle [oh_lo, oh_hi) x [ow_lo, ow_hi), possibly empty */
    const int32_t oh_lo_raw = d2d_div_nonneg(pt + sh - 1, sh), ow_lo_raw = d2d_div_nonneg(pl + sw - 1, sw);
    const int32_t oh_hi_raw = in_h + pt >= kh ? d2d_div_nonneg(in_h + pt - kh, sh) + 1 : 0;
    const int32_t ow_hi_raw = in_w + pl >= kw ? d2d_div_nonneg(in_w + pl - kw, sw) + 1 : 0;
    const int32_t oh_lo = oh_lo_raw < g->out_h ? oh_lo_raw : g->out_h;
    const int32_t ow_lo = ow_lo_raw < out_w ? ow_lo_raw : out_w;
    const int32_t oh_hi = oh_hi_raw < oh_lo ? oh_lo : oh_hi_raw < g->out_h ? oh_hi_raw : g->out_h;
    const int32_t ow_hi = ow_hi_raw < ow_lo ? ow_lo : ow_hi_raw < out_w ? ow_hi_raw : out_w;
    const int32_t cols = ow_hi - ow_lo, n_interior = (oh_hi - oh_lo) * cols;
    conv_border(g, in, w, rq, out, core_id, n_cores, sgn, oh_lo, oh_hi, ow_lo, ow_hi, n_interior);
#ifdef D2D_USE_XPULP
    const int interior_done = n_interior > 0 && conv_interior_4x4(g, in, w, rq, out, core_id, n_cores, sgn,
                                                                   oh_lo, oh_hi, ow_lo, ow_hi);
#else
    const int interior_done = 0;
#endif
    if (n_interior > 0 && !interior_done) {
        int32_t i0, i1;
        d2d_split((n_interior + 2) / 3 * groups, core_id, n_cores, &i0, &i1);
        if (i1 > i0) {
            const int32_t b0 = i0 / groups, b_last = (i1 - 1) / groups;
            const int32_t first = 3 * b0, last = 3 * b_last + 3 < n_interior ? 3 * b_last + 3 : n_interior;
            const int32_t oh = oh_lo + first / cols, ow = ow_lo + first % cols;
            const int32_t c_last = ((i1 - 1) % groups + 1) * 4;
            d2d_window_t win;
            void (*fn)(D2D_RUN_ARGS);
            d2d_pixel_run_t run;
            window_class(g, 0, kh, 0, kw, sgn, rq->lo == 0, &win, &fn);
            run.kick = core_id == 0;
            run.n = last - first;
            run.c_lo = 0;
            run.c_hi = out_c;
            run.c_first = i0 % groups * 4;
            run.c_last = c_last < out_c ? c_last : out_c;
            run.x_list = 0;
            run.o_list = 0;
            run.x = in + ((oh * sh - pt) * in_w + ow * sw - pl) * in_c;
            run.o = out + (oh * out_w + ow) * out_c;
            run.col = ow - ow_lo;
            run.cols = cols;
            run.x_step = sw * in_c;
            run.o_step = out_c;
            run.x_row = sh * in_w * in_c;
            run.o_row = out_w * out_c;
            fn(&win, &run, w, rq);
        }
    }
    if (core_id == 0)
        d2d_dma_kick(); /* a core 0 that did not kick in its interior (else a no-op) */
}

D2D_CONV_HOT void d2d_conv2d_u8_s8(const d2d_tile_geom_t *g, const uint8_t *in, const int8_t *w,
                                   const d2d_requant_t *rq, void *out, int core_id, int n_cores)
{
    conv_general(g, in, w, rq, (uint8_t *)out, core_id, n_cores, 0);
}

D2D_CONV_HOT void d2d_conv2d_s8_s8(const d2d_tile_geom_t *g, const int8_t *in, const int8_t *w,
                                   const d2d_requant_t *rq, void *out, int core_id, int n_cores)
{
    conv_general(g, (const uint8_t *)in, w, rq, (uint8_t *)out, core_id, n_cores, 1);
}

/* Pointwise: the same direct convolution (a 1x1 window is one segment of in_c bytes). */
void d2d_conv1x1_u8_s8(const d2d_tile_geom_t *g, const uint8_t *in, const int8_t *w,
                       const d2d_requant_t *rq, void *out, int core_id, int n_cores)
{
    conv_general(g, in, w, rq, (uint8_t *)out, core_id, n_cores, 0);
}

void d2d_conv1x1_s8_s8(const d2d_tile_geom_t *g, const int8_t *in, const int8_t *w,
                       const d2d_requant_t *rq, void *out, int core_id, int n_cores)
{
    conv_general(g, (const uint8_t *)in, w, rq, (uint8_t *)out, core_id, n_cores, 1);
}
