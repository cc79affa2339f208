/* d2d_conv_plane.c -- 3x3 stride-1 convolutions of one input channel per output channel:
 * the single-input-channel conv (ir.py conv with in_c == 1, e.g. FCNN layer 1) and the
 * depthwise conv (ir.py dwconv). Both slide along output rows with the 9 weights of the
 * channel, pre-multiplied by kappa, in registers and three partial sums in flight, so each
 * input column is loaded once per channel. Rows in the padding get zero weights; columns whose
 * window touches the padding, and other kernel shapes, take bounds-checked scalar paths
 * (single-input-channel: the general conv of d2d_conv.c).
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
#define D2D_C1_CHUNK 16 /* output channels whose records one pass keeps (320 B of stack) */

/* Xpulp path of the single-input-channel 3x3 stride-1 conv, output row oh (the caller
 * guarantees in_w >= 4): a window row is 3 input bytes, read as one word (unaligned lw) whose
 * 4th lane meets a zero weight lane, so an output is 3 dot products of (window-row word, packed
 * weight-row word). The interior columns [ow_lo, ow_end) go 4 pixels a pass (the rest 2), whose
 * 12 (6) words serve every channel through one hardware loop (D2D_HWLOOP_C1X4, _C1X2) over the
 * channels' records (3 packed weight words, kappa, lambda). Every other column (the border ones, and the last
 * interior one, whose 4th lane lies past the row) reads its words at the column a =
 * clamp(q0, 0, in_w - 4) nearest its window start q0 with the weight lanes moved by
 * d = q0 - a (padding columns are then never read, and meet zero weight lanes). Rows in the
 * padding get zero weight words. */
D2D_INLINE void c1_row_xpulp(const d2d_tile_geom_t *g, const uint8_t *in, const int8_t *w, const d2d_requant_t *rq,
                             uint8_t *out, int32_t oh, int32_t ow_lo, int32_t ow_end, int sgn, int lo0)
{
    const int32_t in_h = g->in_h, in_w = g->in_w, out_w = g->out_w, out_c = g->out_c;
    const int32_t r = oh - g->pad_top, pl = g->pad_left;
    const int32_t shift = rq->shift, lo = rq->lo, hi = rq->hi;
    uint32_t rec[5 * D2D_C1_CHUNK], moved[5 * D2D_C1_CHUNK];
    const uint8_t *rows[3];
    int inside[3];
    for (int32_t i = 0; i < 3; i++) {
        inside[i] = r + i >= 0 && r + i < in_h;
        rows[i] = in + (inside[i] ? r + i : 0) * in_w;
    }
    for (int32_t c0 = 0; c0 < out_c; c0 += D2D_C1_CHUNK) {
        const int32_t nc = out_c - c0 < D2D_C1_CHUNK ? out_c - c0 : D2D_C1_CHUNK;
        for (int32_t c = 0; c < nc; c++) {
            for (int32_t i = 0; i < 3; i++) {
                const int8_t *t = w + (c0 + c) * 9 + 3 * i;
                rec[5 * c + i] = inside[i] ? (uint32_t)(uint8_t)t[0] | (uint32_t)(uint8_t)t[1] << 8 |
                                                 (uint32_t)(uint8_t)t[2] << 16
                                           : 0u;
            }
            rec[5 * c + 3] = (uint32_t)rq->kappa[c0 + c];
            rec[5 * c + 4] = (uint32_t)rq->lambda[c0 + c];
        }
        {
            const int32_t q = ow_lo - pl;
            const uint8_t *p0 = rows[0] + q, *p1 = rows[1] + q, *p2 = rows[2] + q;
            uint8_t *o = out + (oh * out_w + ow_lo) * out_c + c0;
            int32_t n = ow_end - ow_lo;
            for (; n >= 4; n -= 4) {
                uint32_t wa[3], wb[3], wc[3], wd[3];
                const uint8_t *p[3] = {p0, p1, p2};
                for (int32_t i = 0; i < 3; i++) {
                    wa[i] = d2d_lw_unaligned(p[i]);
                    wb[i] = d2d_lw_unaligned(p[i] + 1);
                    wc[i] = d2d_lw_unaligned(p[i] + 2);
                    wd[i] = d2d_lw_unaligned(p[i] + 3);
                }
                const uint32_t *rp = rec;
                uint8_t *oo = o;
                D2D_HWLOOP_C1X4(nc, sgn, lo0, rp, wa, wb, wc, wd, oo, out_c, shift, lo, hi);
                p0 += 4; p1 += 4; p2 += 4;
                o += 4 * out_c;
            }
            for (; n > 0; n -= 2) {
                const uint32_t a0 = d2d_lw_unaligned(p0), a1 = d2d_lw_unaligned(p1), a2 = d2d_lw_unaligned(p2);
                /* a last single pixel computes A twice (same bytes to the same place) */
                const int32_t db = n > 1 ? 1 : 0;
                const uint32_t b0 = d2d_lw_unaligned(p0 + db), b1 = d2d_lw_unaligned(p1 + db);
                const uint32_t b2 = d2d_lw_unaligned(p2 + db);
                const uint32_t *rp = rec;
                uint8_t *o0 = o, *o1 = o + db * out_c;
                D2D_HWLOOP_C1X2(nc, sgn, lo0, rp, a0, a1, a2, b0, b1, b2, o0, o1, shift, lo, hi);
                p0 += 2; p1 += 2; p2 += 2;
                o += 2 * out_c;
            }
        }
        for (int32_t ow = 0; ow < out_w; ow++) {
            if (ow >= ow_lo && ow < ow_end) { /* the interior, done above */
                ow = ow_end - 1;
                continue;
            }
            const int32_t q0 = ow - pl, a = q0 < 0 ? 0 : q0 > in_w - 4 ? in_w - 4 : q0, d = q0 - a;
            const uint8_t *p0 = rows[0] + a, *p1 = rows[1] + a, *p2 = rows[2] + a;
            const uint32_t a0 = d2d_lw_unaligned(p0), a1 = d2d_lw_unaligned(p1), a2 = d2d_lw_unaligned(p2);
            const uint32_t *rp = moved;
            uint8_t *o0 = out + (oh * out_w + ow) * out_c + c0, *o1 = o0;
            for (int32_t c = 0; c < nc; c++) {
                for (int32_t i = 0; i < 3; i++) /* lane j of the word meets weight j - d */
                    moved[5 * c + i] = d >= 0 ? rec[5 * c + i] << (8 * d) : rec[5 * c + i] >> (-8 * d);
                moved[5 * c + 3] = rec[5 * c + 3];
                moved[5 * c + 4] = rec[5 * c + 4];
            }
            D2D_HWLOOP_C1X2(nc, sgn, lo0, rp, a0, a1, a2, a0, a1, a2, o0, o1, shift, lo, hi);
        }
    }
}

#define D2D_C1_ROW_ARGS                                                                 \
    const d2d_tile_geom_t *g, const uint8_t *in, const int8_t *w, const d2d_requant_t *rq, uint8_t *out, \
        int32_t oh, int32_t ow_lo, int32_t ow_end
D2D_NOINLINE void c1_row_u8_lo0(D2D_C1_ROW_ARGS) { c1_row_xpulp(g, in, w, rq, out, oh, ow_lo, ow_end, 0, 1); }
D2D_NOINLINE void c1_row_u8(D2D_C1_ROW_ARGS) { c1_row_xpulp(g, in, w, rq, out, oh, ow_lo, ow_end, 0, 0); }
D2D_NOINLINE void c1_row_s8_lo0(D2D_C1_ROW_ARGS) { c1_row_xpulp(g, in, w, rq, out, oh, ow_lo, ow_end, 1, 1); }
D2D_NOINLINE void c1_row_s8(D2D_C1_ROW_ARGS) { c1_row_xpulp(g, in, w, rq, out, oh, ow_lo, ow_end, 1, 0); }

/* The single-input-channel conv, 3x3 stride 1, on rows [oh_begin, oh_end) with Xpulp: by
 * c1_row_* when the tile is at least 4 columns wide and every window starts within 2 columns
 * of it (pad_left <= 2, out_w <= in_w - 1 + pad_left), else per pixel and channel, scalar. */
static void conv_c1_xpulp(const d2d_tile_geom_t *g, const uint8_t *in, const int8_t *w, const d2d_requant_t *rq,
                          uint8_t *out, int32_t oh_begin, int32_t oh_end, int sgn, int kick)
{
    const int32_t out_w = g->out_w, out_c = g->out_c;
    int32_t ow_lo, ow_hi;
    d2d_interior_cols_3x3(g, &ow_lo, &ow_hi);
    const int32_t ow_end = ow_hi > ow_lo ? ow_hi - 1 : ow_lo;
    void (*row)(D2D_C1_ROW_ARGS) = sgn ? (rq->lo == 0 ? c1_row_s8_lo0 : c1_row_s8) : (rq->lo == 0 ? c1_row_u8_lo0 : c1_row_u8);
    const int words = g->in_w >= 4 && g->pad_left <= 2 && out_w <= g->in_w + g->pad_left;
    if (kick) /* start the tile's transfers (d2d_dma_kick; after the first row measured no faster) */
        d2d_dma_kick();
    for (int32_t oh = oh_begin; oh < oh_end; oh++) {
        uint8_t *o = out + oh * out_w * out_c;
        if (words)
            row(g, in, w, rq, out, oh, ow_lo, ow_end);
        else
            for (int32_t c = 0; c < out_c; c++)
                c1_border(g, in, w, rq, o, oh, c, 0, 0, sgn);
    }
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
