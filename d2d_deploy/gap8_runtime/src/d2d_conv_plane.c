/* d2d_conv_plane.c -- 3x3 stride-1 convolutions of one input channel per output channel:
 * the single-input-channel conv (ir.py conv with in_c == 1, e.g. FCNN layer 1) and the
 * depthwise conv (ir.py dwconv). The portable path of both slides along output rows with the 9
 * weights of the channel, pre-multiplied by kappa, in registers and three partial sums in
 * flight, so each input column is loaded once per channel. Rows in the padding get zero
 * weights; columns whose window touches the padding, and other kernel shapes, take
 * bounds-checked scalar paths (single-input-channel: the general conv of d2d_conv.c). With
 * D2D_USE_XPULP the single-input-channel 3x3 stride-1 conv runs c1_rows_xpulp instead (pixel
 * pairs, window-row words against packed weight rows, hardware loops over the channels).
 */
#include "d2d_kernels_internal.h"

#if defined(__GNUC__) && !defined(__clang__)
/* see d2d_conv.c: allocate registers before scheduling */
#pragma GCC optimize("no-schedule-insns")
#endif

/* Scalar conv of output pixel (oh, ow), channel c, in_c == 1, 3x3 (bounds-checked). */
D2D_INLINE void c1_pixel_scalar(const d2d_tile_geom_t *g, const uint8_t *in, const int8_t *w9,
                                const d2d_requant_t *rq, uint8_t *o, int32_t oh, int32_t ow,
                                int32_t c, int sgn)
{
    const int32_t in_h = g->in_h, in_w = g->in_w;
    const int32_t r0 = oh - g->pad_top, q0 = ow - g->pad_left;
    int32_t acc = 0;
    for (int32_t i = 0; i < 3; i++)
        for (int32_t j = 0; j < 3; j++)
            if (r0 + i >= 0 && r0 + i < in_h && q0 + j >= 0 && q0 + j < in_w)
                acc += d2d_ld(in, (r0 + i) * in_w + q0 + j, sgn) * w9[i * 3 + j];
    *o = (uint8_t)d2d_requant(acc, rq->kappa[c], rq->lambda[c], rq->shift, rq->lo, rq->hi);
}

D2D_NOINLINE void c1_pixel_u8(const d2d_tile_geom_t *g, const uint8_t *in, const int8_t *w9,
                              const d2d_requant_t *rq, uint8_t *o, int32_t oh, int32_t ow, int32_t c)
{
    c1_pixel_scalar(g, in, w9, rq, o, oh, ow, c, 0);
}

D2D_NOINLINE void c1_pixel_s8(const d2d_tile_geom_t *g, const uint8_t *in, const int8_t *w9,
                              const d2d_requant_t *rq, uint8_t *o, int32_t oh, int32_t ow, int32_t c)
{
    c1_pixel_scalar(g, in, w9, rq, o, oh, ow, c, 1);
}

/* One column of the 3x3 window: rows r0..r2 at element offset q. */
#define D2D_COL(q)                                                                      \
    do {                                                                                \
        x0 = d2d_ld(r0, (q), sgn); x1 = d2d_ld(r1, (q), sgn); x2 = d2d_ld(r2, (q), sgn); \
    } while (0)

/* Slide one column: P (completes, column j=2), Q (j=1), R (starts, j=0); emit P. */
#define D2D_SLIDE(P, Q, R)                                                              \
    do {                                                                                \
        D2D_COL(0);                                                                     \
        P += w02 * x0 + w12 * x1 + w22 * x2;                                            \
        Q += w01 * x0 + w11 * x1 + w21 * x2;                                            \
        R = w00 * x0 + w10 * x1 + w20 * x2;                                             \
        *o = (uint8_t)d2d_clamp((P + lambda) >> shift, lo, hi);                         \
        o += ostride; r0 += ips; r1 += ips; r2 += ips;                                  \
    } while (0)

/* n >= 1 consecutive interior outputs of a 3x3 stride-1 single-channel plane. r0..r2: the
 * three input rows at the first window's first column, elements ips bytes apart; W: the nine
 * weights already multiplied by kappa (rows in the padding zeroed); o: first output byte,
 * outputs ostride bytes apart. Exact: W*x sums are kappa*acc partial sums, which the
 * quantizer's bound keeps inside int32. */
D2D_INLINE void plane3x3_row(const uint8_t *r0, const uint8_t *r1, const uint8_t *r2, int32_t ips,
                             int32_t n, const int32_t W[9], int32_t lambda, int32_t shift,
                             int32_t lo, int32_t hi, uint8_t *o, int32_t ostride, int sgn)
{
    const int32_t w00 = W[0], w01 = W[1], w02 = W[2], w10 = W[3], w11 = W[4], w12 = W[5];
    const int32_t w20 = W[6], w21 = W[7], w22 = W[8];
    int32_t x0, x1, x2, A, B, C;
    D2D_COL(0);
    A = w00 * x0 + w10 * x1 + w20 * x2;
    D2D_COL(ips);
    A += w01 * x0 + w11 * x1 + w21 * x2;
    B = w00 * x0 + w10 * x1 + w20 * x2;
    r0 += 2 * ips; r1 += 2 * ips; r2 += 2 * ips;
    for (; n >= 3; n -= 3) {
        D2D_SLIDE(A, B, C);
        D2D_SLIDE(B, C, A);
        D2D_SLIDE(C, A, B);
    }
    if (n >= 1)
        D2D_SLIDE(A, B, C);
    if (n >= 2)
        D2D_SLIDE(B, C, A);
}

/* Instances: single-input-channel (ips == 1 folded) with lo == 0 folded or not, and depthwise
 * (ips = in_c), per input type. */
#define D2D_PLANE_ARGS                                                                  \
    const uint8_t *r0, const uint8_t *r1, const uint8_t *r2, int32_t ips, int32_t n,   \
        const int32_t W[9], int32_t lambda, int32_t shift, int32_t lo, int32_t hi, uint8_t *o, \
        int32_t ostride
#ifndef D2D_USE_XPULP /* with Xpulp, conv_c1_xpulp runs instead */
D2D_NOINLINE void plane_c1_u8_lo0(D2D_PLANE_ARGS)
{
    (void)ips; (void)lo;
    plane3x3_row(r0, r1, r2, 1, n, W, lambda, shift, 0, hi, o, ostride, 0);
}
D2D_NOINLINE void plane_c1_s8_lo0(D2D_PLANE_ARGS)
{
    (void)ips; (void)lo;
    plane3x3_row(r0, r1, r2, 1, n, W, lambda, shift, 0, hi, o, ostride, 1);
}
D2D_NOINLINE void plane_c1_u8(D2D_PLANE_ARGS)
{
    (void)ips;
    plane3x3_row(r0, r1, r2, 1, n, W, lambda, shift, lo, hi, o, ostride, 0);
}
D2D_NOINLINE void plane_c1_s8(D2D_PLANE_ARGS)
{
    (void)ips;
    plane3x3_row(r0, r1, r2, 1, n, W, lambda, shift, lo, hi, o, ostride, 1);
}
#endif
D2D_NOINLINE void plane_dw_u8(D2D_PLANE_ARGS)
{
    plane3x3_row(r0, r1, r2, ips, n, W, lambda, shift, lo, hi, o, ostride, 0);
}
D2D_NOINLINE void plane_dw_s8(D2D_PLANE_ARGS)
{
    plane3x3_row(r0, r1, r2, ips, n, W, lambda, shift, lo, hi, o, ostride, 1);
}

typedef void (*d2d_plane_fn)(D2D_PLANE_ARGS);

/* Output row oh of one channel of a 3x3 stride-1 plane conv, sliding with fn (single-input-
 * channel conv: ips = 1, w9 the channel's weights; depthwise: ips = in_c). `in` points at the plane's first element,
 * o at output (oh, 0) of the channel; ow in [ow_lo, ow_hi) are interior. */
static void plane3x3_out_row(d2d_plane_fn fn, const d2d_tile_geom_t *g, const uint8_t *in,
                             int32_t ips, const int8_t *w9, int32_t kappa, int32_t lambda,
                             const d2d_requant_t *rq, int32_t oh, int32_t ow_lo, int32_t ow_hi,
                             uint8_t *o, int32_t ostride)
{
    const int32_t in_h = g->in_h, in_w = g->in_w, r = oh - g->pad_top;
    const uint8_t *rows[3];
    int32_t W[9];
    for (int32_t i = 0; i < 3; i++) {
        const int inside = r + i >= 0 && r + i < in_h;
        /* a padding row: zero weights, read any real row */
        rows[i] = in + ((inside ? r + i : 0) * in_w + ow_lo - g->pad_left) * ips;
        for (int32_t j = 0; j < 3; j++)
            W[i * 3 + j] = inside ? kappa * w9[i * 3 + j] : 0;
    }
    fn(rows[0], rows[1], rows[2], ips, ow_hi - ow_lo, W, lambda, rq->shift, rq->lo, rq->hi,
       o + ow_lo * ostride, ostride);
}

D2D_INLINE int d2d_is_3x3_s1(const d2d_tile_geom_t *g)
{
    return g->kh == 3 && g->kw == 3 && g->sh == 1 && g->sw == 1;
}

/* Interior output columns [*lo, *hi) of a 3x3 stride-1 window; *hi == *lo when there are none,
 * so [0, *lo) and [*hi, out_w) are always exactly the border columns. */
D2D_INLINE void d2d_interior_cols_3x3(const d2d_tile_geom_t *g, int32_t *lo, int32_t *hi)
{
    const int32_t out_w = g->out_w;
    const int32_t a = g->pad_left, b = (int32_t)g->in_w + g->pad_left - 2;
    *lo = a < out_w ? a : out_w;
    *hi = b < out_w ? b : out_w;
    if (*hi < *lo)
        *hi = *lo;
}

/* The border columns [0, ow_lo) and [ow_hi, out_w) of output row oh, channel c, scalar. */
D2D_INLINE void c1_border(const d2d_tile_geom_t *g, const uint8_t *in, const int8_t *w, const d2d_requant_t *rq,
                          uint8_t *o_row, int32_t oh, int32_t c, int32_t ow_lo, int32_t ow_hi, int sgn)
{
    const int32_t out_c = g->out_c;
    for (int32_t ow = 0; ow < ow_lo; ow++)
        (sgn ? c1_pixel_s8 : c1_pixel_u8)(g, in, w + c * 9, rq, o_row + ow * out_c + c, oh, ow, c);
    for (int32_t ow = ow_hi; ow < g->out_w; ow++)
        (sgn ? c1_pixel_s8 : c1_pixel_u8)(g, in, w + c * 9, rq, o_row + ow * out_c + c, oh, ow, c);
}

#ifdef D2D_USE_XPULP
#define D2D_C1_CHUNK 16 /* output channels whose records one pass keeps (512 B of stack) */

/* The records (d2d_xpulp.h, D2D_C1_RECORD_WORDS words each) of output channels [c0, c0 + nc).
 * A channel's 9 weight bytes are read as 3 words at bytes 0, 3 and 5 of them (all inside its
 * 9 bytes). */
D2D_NOINLINE void c1_records(uint32_t *rec, const int8_t *w, const d2d_requant_t *rq, int32_t c0, int32_t nc)
{
    const int8_t *t = w + c0 * 9;
    for (int32_t c = 0; c < nc; c++, rec += D2D_C1_RECORD_WORDS, t += 9) {
        const uint32_t r0 = d2d_lw_unaligned(t) & 0xffffffu, r1 = d2d_lw_unaligned(t + 3) & 0xffffffu;
        const uint32_t r2 = d2d_lw_unaligned(t + 5) >> 8;
        rec[0] = r0;
        rec[1] = r1;
        rec[2] = r2;
        rec[3] = (uint32_t)rq->kappa[c0 + c];
        rec[4] = (uint32_t)rq->lambda[c0 + c];
        rec[5] = r0 << 8;
        rec[6] = r1 << 8;
        rec[7] = r2 << 8;
    }
}

/* A window row's word for the pair of windows starting at column q of `row` (in_w >= 4 bytes;
 * NULL: a row in the padding): lane j is row[q + j], or 0 where q + j is outside [0, in_w)
 * (the padding). Read at the nearest column a in [0, in_w - 4] and moved by the lanes between. */
D2D_INLINE uint32_t c1_word(const uint8_t *row, int32_t q, int32_t in_w)
{
    if (row == NULL)
        return 0u;
    const int32_t a = q < 0 ? 0 : q > in_w - 4 ? in_w - 4 : q, s = q - a;
    const uint32_t v = d2d_lw_unaligned(row + a);
    if (s == 0)
        return v;
    if (s <= -4 || s >= 4)
        return 0u;
    return s < 0 ? v << (-8 * s) : v >> (8 * s);
}

/* The words of n_rows window rows (NULL: in the padding) for a pass at column q: row i's pass
 * pointer p[i] = rows[i] + q when the pass's columns q..q+4n-3 are in the row, else into
 * edge[i * n .. i * n + n - 1], its columns q..q+4n-1 as c1_word words (a call: inlined, its
 * column arithmetic turns into induction variables of the pass loop); a padding row's is
 * `zeros` (at least 4n - 2 zero bytes), whose words are 0. */
D2D_NOINLINE void c1_pass_rows(const uint8_t *const *rows, int32_t n_rows, int32_t n, int32_t q, int32_t in_w,
                               const uint8_t *zeros, uint32_t *edge, const uint8_t **p)
{
    const int inside = q >= 0 && q + 4 * n - 2 <= in_w;
    for (int32_t i = 0; i < n_rows; i++) {
        if (rows[i] == NULL) {
            p[i] = zeros;
        } else if (inside) {
            p[i] = rows[i] + q;
        } else {
            for (int32_t j = 0; j < n; j++)
                edge[i * n + j] = c1_word(rows[i], q + 4 * j, in_w);
            p[i] = (const uint8_t *)&edge[i * n];
        }
    }
}

/* The pairs of output row o_row (window rows rows[0..2], NULL in the padding) from pixel ow on,
 * one at a time (D2D_HWLOOP_C1X2); a last odd pixel as a pair whose second word is the first
 * moved up a lane. */
D2D_NOINLINE void c1_row_pairs(const d2d_tile_geom_t *g, const uint8_t *const *rows, const uint32_t *rec, int32_t nc,
                               int32_t ow, int32_t shift, int32_t lo, int32_t hi, uint8_t *o_row, int sgn, int lo0)
{
    const int32_t in_w = g->in_w, out_w = g->out_w, out_c = g->out_c, pl = g->pad_left;
    for (; ow < out_w; ow += 2) {
        uint32_t xa[3], xb[3];
        const int pair = ow + 1 < out_w;
        for (int32_t i = 0; i < 3; i++) {
            xa[i] = c1_word(rows[i], ow - pl, in_w);
            xb[i] = pair ? xa[i] : xa[i] << 8;
        }
        const uint32_t *rp = rec;
        uint8_t *o0 = o_row + ow * out_c, *o1 = o0 + (pair ? out_c : 0);
        D2D_HWLOOP_C1X2(nc, sgn, lo0, rp, xa, xb, o0, o1, shift, lo, hi);
    }
}

/* Xpulp path of the single-input-channel 3x3 stride-1 conv on output rows [oh_begin, oh_end)
 * (in_w >= 4), per chunk of D2D_C1_CHUNK output channels whose records are built once. Output
 * pixels go in pairs (d2d_xpulp.h). Three output rows at a time (their 5 input rows) take 4
 * pixels a pass through D2D_HWLOOP_C1X12; the last one or two rows of the range 8 pixels a pass
 * through D2D_HWLOOP_C1X8; each pass's words serve every channel of the chunk. The pixels left
 * after the last full pass go pair by pair (c1_row_pairs). A pair's words cover window columns
 * q..q+3; where they leave the row (the border columns) they are read at the nearest in-row
 * column and moved (c1_word), so padding columns are never read and meet zero lanes; rows in
 * the padding read a zero buffer: every pixel takes the same loops. kick: start the tile's
 * transfers (d2d_dma_kick) after the first pass, once the loops' code is in the icache. */
D2D_INLINE void c1_rows_xpulp(const d2d_tile_geom_t *g, const uint8_t *in, const int8_t *w, const d2d_requant_t *rq,
                              uint8_t *out, int32_t oh_begin, int32_t oh_end, int sgn, int lo0, int kick)
{
    const int32_t in_h = g->in_h, in_w = g->in_w, out_w = g->out_w, out_c = g->out_c, pl = g->pad_left;
    const int32_t shift = rq->shift, lo = rq->lo, hi = rq->hi, ors = out_w * out_c;
    const uint32_t zeros[3] = {0u, 0u, 0u};
    uint32_t rec[D2D_C1_RECORD_WORDS * D2D_C1_CHUNK];
    for (int32_t c0 = 0; c0 < out_c; c0 += D2D_C1_CHUNK) {
        const int32_t nc = out_c - c0 < D2D_C1_CHUNK ? out_c - c0 : D2D_C1_CHUNK;
        c1_records(rec, w, rq, c0, nc);
        for (int32_t oh = oh_begin; oh < oh_end;) {
            const int32_t r = oh - g->pad_top, group = oh + 3 <= oh_end;
            const uint8_t *rows[5];
            int real = 1; /* every input row of the group (or row) is in the tile */
            for (int32_t i = 0; i < 5; i++) {
                rows[i] = r + i >= 0 && r + i < in_h ? in + (r + i) * in_w : NULL;
                real &= rows[i] != NULL || i >= (group ? 5 : 3);
            }
            uint8_t *o_row = out + oh * ors + c0;
            int32_t ow = 0;
            if (group) {
                for (; ow + 4 <= out_w; ow += 4) {
                    const uint8_t *p0, *p1, *p2, *p3, *p4;
                    uint32_t edge[5 * 2];
                    const int32_t q = ow - pl;
                    if (real && q >= 0 && q + 6 <= in_w) {
                        p0 = rows[0] + q; p1 = rows[1] + q; p2 = rows[2] + q; p3 = rows[3] + q; p4 = rows[4] + q;
                    } else {
                        const uint8_t *p[5];
                        c1_pass_rows(rows, 5, 2, q, in_w, (const uint8_t *)zeros, edge, p);
                        p0 = p[0]; p1 = p[1]; p2 = p[2]; p3 = p[3]; p4 = p[4];
                    }
                    const uint32_t *rp = rec;
                    uint8_t *o = o_row + ow * out_c;
                    D2D_HWLOOP_C1X12(nc, sgn, lo0, rp, p0, p1, p2, p3, p4, o, out_c, ors, shift, lo, hi);
                    if (kick) { /* the loop's code is in the icache now: start the tile's transfers
                                 * (GVSoC gap8_revc, FCNN conv1: 382,576 cycles kicked at the kernel's
                                 * start, 282,170 here) */
                        d2d_dma_kick();
                        kick = 0;
                    }
                }
                for (int32_t j = 0; j < 3 && ow < out_w; j++)
                    c1_row_pairs(g, rows + j, rec, nc, ow, shift, lo, hi, o_row + j * ors, sgn, lo0);
                oh += 3;
            } else {
                for (; ow + 8 <= out_w; ow += 8) {
                    const uint8_t *p0, *p1, *p2;
                    uint32_t edge[3 * 3];
                    const int32_t q = ow - pl;
                    if (real && q >= 0 && q + 10 <= in_w) {
                        p0 = rows[0] + q; p1 = rows[1] + q; p2 = rows[2] + q;
                    } else {
                        const uint8_t *p[3];
                        c1_pass_rows(rows, 3, 3, q, in_w, (const uint8_t *)zeros, edge, p);
                        p0 = p[0]; p1 = p[1]; p2 = p[2];
                    }
                    const uint32_t *rp = rec;
                    uint8_t *o = o_row + ow * out_c;
                    D2D_HWLOOP_C1X8(nc, sgn, lo0, rp, p0, p1, p2, o, out_c, shift, lo, hi);
                    if (kick) {
                        d2d_dma_kick();
                        kick = 0;
                    }
                }
                if (ow < out_w)
                    c1_row_pairs(g, rows, rec, nc, ow, shift, lo, hi, o_row, sgn, lo0);
                oh++;
            }
        }
    }
    if (kick) /* no full pass ran */
        d2d_dma_kick();
}

#define D2D_C1_ROWS_ARGS                                                                \
    const d2d_tile_geom_t *g, const uint8_t *in, const int8_t *w, const d2d_requant_t *rq, uint8_t *out, \
        int32_t oh_begin, int32_t oh_end, int kick
D2D_NOINLINE void c1_rows_u8_lo0(D2D_C1_ROWS_ARGS) { c1_rows_xpulp(g, in, w, rq, out, oh_begin, oh_end, 0, 1, kick); }
D2D_NOINLINE void c1_rows_u8(D2D_C1_ROWS_ARGS) { c1_rows_xpulp(g, in, w, rq, out, oh_begin, oh_end, 0, 0, kick); }
D2D_NOINLINE void c1_rows_s8_lo0(D2D_C1_ROWS_ARGS) { c1_rows_xpulp(g, in, w, rq, out, oh_begin, oh_end, 1, 1, kick); }
D2D_NOINLINE void c1_rows_s8(D2D_C1_ROWS_ARGS) { c1_rows_xpulp(g, in, w, rq, out, oh_begin, oh_end, 1, 0, kick); }

/* The single-input-channel conv, 3x3 stride 1, on rows [oh_begin, oh_end) with Xpulp: by
 * c1_rows_* when the tile is at least 4 columns wide, else per pixel and channel, scalar. */
static void conv_c1_xpulp(const d2d_tile_geom_t *g, const uint8_t *in, const int8_t *w, const d2d_requant_t *rq,
                          uint8_t *out, int32_t oh_begin, int32_t oh_end, int sgn, int kick)
{
    const int32_t out_w = g->out_w, out_c = g->out_c;
    if (g->in_w >= 4) { /* kicks the tile's transfers (d2d_dma_kick) after its first pass */
        (sgn ? (rq->lo == 0 ? c1_rows_s8_lo0 : c1_rows_s8) : (rq->lo == 0 ? c1_rows_u8_lo0 : c1_rows_u8))(
            g, in, w, rq, out, oh_begin, oh_end, kick);
        return;
    }
    if (kick) /* start the tile's transfers (d2d_dma_kick) */
        d2d_dma_kick();
    for (int32_t oh = oh_begin; oh < oh_end; oh++)
        for (int32_t c = 0; c < out_c; c++)
            c1_border(g, in, w, rq, out + oh * out_w * out_c, oh, c, 0, 0, sgn);
}
#endif

D2D_INLINE void conv_c1(const d2d_tile_geom_t *g, const uint8_t *in, const int8_t *w,
                        const d2d_requant_t *rq, uint8_t *out, int core_id, int n_cores, int sgn)
{
    int32_t oh_begin, oh_end;
    if (!d2d_is_3x3_s1(g)) {
        if (sgn)
            d2d_conv2d_s8_s8(g, (const int8_t *)in, w, rq, out, core_id, n_cores);
        else
            d2d_conv2d_u8_s8(g, in, w, rq, out, core_id, n_cores);
        return;
    }
    d2d_split(g->out_h, core_id, n_cores, &oh_begin, &oh_end);
#ifdef D2D_USE_XPULP
    conv_c1_xpulp(g, in, w, rq, out, oh_begin, oh_end, sgn, core_id == 0);
#else
    const int32_t out_w = g->out_w, out_c = g->out_c;
    int32_t ow_lo, ow_hi;
    if (core_id == 0) /* start the tile's transfers (d2d_dma_kick) */
        d2d_dma_kick();
    const d2d_plane_fn fn = sgn ? (rq->lo == 0 ? plane_c1_s8_lo0 : plane_c1_s8)
                                : (rq->lo == 0 ? plane_c1_u8_lo0 : plane_c1_u8);
    d2d_interior_cols_3x3(g, &ow_lo, &ow_hi);
    for (int32_t c = 0; c < out_c; c++) {
        for (int32_t oh = oh_begin; oh < oh_end; oh++) {
            uint8_t *o = out + oh * out_w * out_c;
            if (ow_hi > ow_lo)
                plane3x3_out_row(fn, g, in, 1, w + c * 9, rq->kappa[c], rq->lambda[c], rq, oh, ow_lo,
                                 ow_hi, o + c, out_c);
            c1_border(g, in, w, rq, o, oh, c, ow_lo, ow_hi, sgn);
        }
    }
#endif
}

/* Scalar depthwise output pixel (oh, ow), all channels, padding bounds-checked. */
D2D_INLINE void dw_pixel_scalar(const d2d_tile_geom_t *g, const uint8_t *in, const int8_t *w,
                                const d2d_requant_t *rq, uint8_t *o, int32_t oh, int32_t ow,
                                int32_t c_begin, int32_t c_end, int sgn)
{
    const int32_t in_h = g->in_h, in_w = g->in_w, C = g->in_c, kh = g->kh, kw = g->kw;
    const int32_t r0 = oh * g->sh - g->pad_top, q0 = ow * g->sw - g->pad_left;
    const int32_t i_begin = r0 < 0 ? -r0 : 0, i_end = in_h - r0 < kh ? in_h - r0 : kh;
    const int32_t j_begin = q0 < 0 ? -q0 : 0, j_end = in_w - q0 < kw ? in_w - q0 : kw;
    for (int32_t c = c_begin; c < c_end; c++) {
        int32_t acc = 0;
        for (int32_t i = i_begin; i < i_end; i++)
            for (int32_t j = j_begin; j < j_end; j++)
                acc += d2d_ld(in, ((r0 + i) * in_w + q0 + j) * C + c, sgn) * w[(c * kh + i) * kw + j];
        o[c] = (uint8_t)d2d_requant(acc, rq->kappa[c], rq->lambda[c], rq->shift, rq->lo, rq->hi);
    }
}

D2D_NOINLINE void dw_pixel_u8(const d2d_tile_geom_t *g, const uint8_t *in, const int8_t *w,
                             const d2d_requant_t *rq, uint8_t *o, int32_t oh, int32_t ow,
                             int32_t c_begin, int32_t c_end)
{
    dw_pixel_scalar(g, in, w, rq, o, oh, ow, c_begin, c_end, 0);
}

D2D_NOINLINE void dw_pixel_s8(const d2d_tile_geom_t *g, const uint8_t *in, const int8_t *w,
                             const d2d_requant_t *rq, uint8_t *o, int32_t oh, int32_t ow,
                             int32_t c_begin, int32_t c_end)
{
    dw_pixel_scalar(g, in, w, rq, o, oh, ow, c_begin, c_end, 1);
}

D2D_INLINE void dwconv(const d2d_tile_geom_t *g, const uint8_t *in, const int8_t *w,
                       const d2d_requant_t *rq, uint8_t *out, int core_id, int n_cores, int sgn)
{
    const int32_t out_w = g->out_w, C = g->out_c;
    int32_t oh_begin, oh_end, ow_lo, ow_hi;
    d2d_split(g->out_h, core_id, n_cores, &oh_begin, &oh_end);
    if (!d2d_is_3x3_s1(g)) {
        for (int32_t oh = oh_begin; oh < oh_end; oh++)
            for (int32_t ow = 0; ow < out_w; ow++)
                (sgn ? dw_pixel_s8 : dw_pixel_u8)(g, in, w, rq, out + (oh * out_w + ow) * C, oh, ow, 0, C);
        return;
    }
    d2d_interior_cols_3x3(g, &ow_lo, &ow_hi);
    if (core_id == 0) /* start the tile's transfers (d2d_dma_kick) */
        d2d_dma_kick();
    for (int32_t c = 0; c < C; c++) {
        for (int32_t oh = oh_begin; oh < oh_end; oh++) {
            uint8_t *o = out + oh * out_w * C;
            if (ow_hi > ow_lo)
                plane3x3_out_row(sgn ? plane_dw_s8 : plane_dw_u8, g, in + c, C, w + c * 9, rq->kappa[c],
                                 rq->lambda[c], rq, oh, ow_lo, ow_hi, o + c, C);
            for (int32_t ow = 0; ow < ow_lo; ow++)
                (sgn ? dw_pixel_s8 : dw_pixel_u8)(g, in, w, rq, o + ow * C, oh, ow, c, c + 1);
            for (int32_t ow = ow_hi; ow < out_w; ow++)
                (sgn ? dw_pixel_s8 : dw_pixel_u8)(g, in, w, rq, o + ow * C, oh, ow, c, c + 1);
        }
    }
}

void d2d_conv2d_c1_u8_s8(const d2d_tile_geom_t *g, const uint8_t *in, const int8_t *w,
                         const d2d_requant_t *rq, void *out, int core_id, int n_cores)
{
    conv_c1(g, in, w, rq, (uint8_t *)out, core_id, n_cores, 0);
}

void d2d_conv2d_c1_s8_s8(const d2d_tile_geom_t *g, const int8_t *in, const int8_t *w,
                         const d2d_requant_t *rq, void *out, int core_id, int n_cores)
{
    conv_c1(g, (const uint8_t *)in, w, rq, (uint8_t *)out, core_id, n_cores, 1);
}

void d2d_dwconv2d_u8_s8(const d2d_tile_geom_t *g, const uint8_t *in, const int8_t *w,
                        const d2d_requant_t *rq, void *out, int core_id, int n_cores)
{
    dwconv(g, in, w, rq, (uint8_t *)out, core_id, n_cores, 0);
}

void d2d_dwconv2d_s8_s8(const d2d_tile_geom_t *g, const int8_t *in, const int8_t *w,
                        const d2d_requant_t *rq, void *out, int core_id, int n_cores)
{
    dwconv(g, (const uint8_t *)in, w, rq, (uint8_t *)out, core_id, n_cores, 1);
}
