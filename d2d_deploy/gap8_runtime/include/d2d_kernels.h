/* d2d_kernels.h -- the int8 kernels of gap8_runtime (PULP-NN style), one L1 tile per call.
 *
 * Semantics are exactly d2d_deploy/ir.py. Conventions shared by every kernel:
 *  - Activations are HWC contiguous bytes (channels innermost). An input tile is the
 *    UNPADDED tile (in_h x in_w x in_c); the zero padding (pad_top, pad_left, pad_bottom,
 *    pad_right) is imagined around it. The output tile is out_h x out_w x out_c, contiguous.
 *  - Weights are int8 [out_c][kh][kw][in_c] (depthwise: [c][kh][kw]); the pointer is at the
 *    tile's first output channel (rows of the layer's weight array are contiguous).
 *  - Requantization per output channel c (d2d_requant_t):
 *        t = kappa[c] * acc + lambda[c]          (int32; the quantizer proved |t| < 2^31)
 *        y = clamp(t >> shift, lo, hi)           (arithmetic shift = floor)
 *    The OUTPUT TYPE IS SET BY THE CLAMP RANGE: every kernel stores the byte (uint8_t)y, which is
 *    y itself for a uint8 output (0 <= lo <= hi <= 255) and y's two's complement for an int8
 *    output (-128 <= lo <= hi <= 127). Hence `void *out` and no output-type variants.
 *  - Input types are in the name, CMSIS-NN style: d2d_<kernel>_<input>_<weight>, with u8 =
 *    uint8_t activations and s8 = int8_t. Weights are always s8.
 *  - Work split: each kernel takes (core_id, n_cores), 0 <= core_id < n_cores. Cores write
 *    disjoint parts of the output, except that a byte may be written by two cores with the
 *    same value (the Xpulp conv's overlapping last block of a row, d2d_conv.c), and share
 *    nothing else writable; no core reads what another writes and there is no barrier inside
 *    a kernel (except decode, see there), so calling core ids one after the other (host
 *    backend) or concurrently (GAP8) gives the same bytes. Every core must be called with the same
 *    arguments except core_id.
 *  - Alignment: kappa and lambda must be 4-byte aligned; activations and weights
 *    may have any alignment (word-wide paths check alignment at run time).
 *  - The portable C99 path is the default; -DD2D_USE_XPULP selects the GAP8 Xpulp path of
 *    conv / pointwise / single-input-channel conv / linear (same results): 4-lane dot products,
 *    post-increment and register-offset loads and stores, hardware loops (whole inner loops as
 *    one asm block on Debian's GCC), p.addN + p.clipu requantization (d2d_xpulp.h).
 *
 * Which kernel a layer uses (d2d_deploy/kernel_select.py `kernel_function` is the one rule):
 *   conv, kh == kw == 1            -> d2d_conv1x1_*     (pointwise)
 *   conv, in_c == 1                -> d2d_conv2d_c1_*   (sliding window; 3x3 stride 1 fast path)
 *   conv, otherwise                -> d2d_conv2d_*
 *   dwconv -> d2d_dwconv2d_*; maxpool -> d2d_maxpool_*; avgpool -> d2d_avgpool_*;
 *   add -> d2d_add_<x0>_<x1>; linear -> d2d_linear_*; decode -> d2d_decode_s8.
 * The convolutions read the input tile in place (direct convolution over the window rows,
 * which are contiguous in HWC) instead of copying im2col columns, and border pixels whose window
 * touches the padding take a bounds-checked path. Conv layers with padding and C_in % 4 == 0
 * (kernel_select.py pads_input) have a padded tile's input landed in L1 with room for its
 * padding (the tile loop's DMA), which d2d_zero_pad_hwc zeroes (its own fork of the tile loop,
 * d2d_exec.c), and run d2d_conv2d_* on it as an unpadded tile, so that no pixel takes the border
 * path. Scratch memory: decode's per-core sums; d2d_deploy/kernel_select.py scratch_bytes()
 * is the one formula.
 */
#ifndef D2D_KERNELS_H
#define D2D_KERNELS_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Register blocking of d2d_conv2d_* / d2d_conv1x1_*: 4 output channels x this many output
 * pixels (of one window class, in row-major order, crossing row ends) per inner loop. The
 * Xpulp build's interior (in_c, out_c multiples of 4) blocks 4 pixels of one output row
 * instead, each row's last 1..3 pixels in one block of this size. */
#define D2D_CONV_BLOCK_PIXELS 3

/* Geometry of one tile (see d2d_deploy/planner/types.py Tile). For dwconv/pool in_c == out_c.
 * Output pixel (oh, ow) reads input rows oh*sh - pad_top + i (i < kh) and columns
 * ow*sw - pad_left + j (j < kw); those outside [0, in_h) x [0, in_w) are the zero padding.
 * The caller guarantees every window lies inside the padded tile:
 *   (out_h - 1) * sh + kh <= pad_top + in_h + pad_bottom   (same for w; floor mode may leave
 *   trailing input rows unused). kh, kw, sh, sw >= 1; all dimensions >= 1; every tile buffer
 *   < 2^31 bytes (an L1 tile is far smaller). A window entirely inside the padding (pad >=
 *   kernel, which PyTorch forbids) gives acc = 0. */
typedef struct d2d_tile_geom {
    uint16_t in_h, in_w, in_c;    /* unpadded input tile, HWC */
    uint16_t out_h, out_w, out_c; /* output tile, HWC */
    uint8_t kh, kw;               /* kernel (window) height, width */
    uint8_t sh, sw;               /* stride */
    uint8_t pad_top, pad_left, pad_bottom, pad_right; /* zeros imagined around the input tile */
} d2d_tile_geom_t;

/* Per-output-channel requantization of an int32 accumulator (see the file comment). */
typedef struct d2d_requant {
    const int32_t *kappa;  /* [out_c] int32, at the tile's first output channel, 4-byte aligned */
    const int32_t *lambda; /* [out_c] int32 (bias, BN, rounding term folded in), 4-byte aligned */
    int32_t shift;         /* 0..31 */
    int32_t lo, hi;        /* clamp range; selects the output type (see above) */
} d2d_requant_t;

/* Residual add parameters (layer constants, ir.py `add`). */
typedef struct d2d_add_params {
    int32_t kappa0, kappa1; /* multipliers of x0 and x1 */
    int32_t lambda;         /* offset incl. rounding term */
    int32_t shift;          /* 0..31 */
    int32_t lo, hi;         /* clamp range; selects the output type */
} d2d_add_params_t;

/* ---- convolutions: one signature for all variants, so codegen can pick by name ----------
 * g       tile geometry; weights in [kh][kw][in_c] rows, g->out_c rows from `w`.
 * in      input tile, g->in_h * g->in_w * g->in_c bytes, type per the name.
 * w       int8 weights, g->out_c * g->kh * g->kw * g->in_c bytes (dwconv: g->out_c * kh * kw).
 * rq      requantization (kappa/lambda: g->out_c entries each).
 * out     output tile, g->out_h * g->out_w * g->out_c bytes.
 * Work split (d2d_conv2d_*, d2d_conv1x1_*): the interior output pixels (windows clear of the
 * padding), row-major in 3-pixel blocks (Xpulp, in_c and out_c multiples of 4: 4-pixel blocks
 * along each row, a row's last 1..3 pixels one 3-pixel block), as work items (block, group of
 * 4 output channels) dealt out in contiguous equal runs; the border pixels, ordered to keep each clipped-window
 * class together: with at least n_cores channel groups every core takes them all for its own
 * groups, else the cores form groups x (n_cores / groups) parts and each takes one part's
 * blocks for one group; d2d_conv2d_c1_* and d2d_dwconv2d_*: contiguous ranges of output rows. */

/* General conv: direct convolution, 4 output channels x D2D_CONV_BLOCK_PIXELS output pixels
 * register-blocked over the kh window rows of kw*in_c contiguous bytes, read in place (no
 * im2col copy). Windows clipped by the padding are blocked by class (top row, left column,
 * ...) through the same loop. Fastest when in_c % 4 == 0 and out_c % 4 == 0 (Xpulp: a block's
 * whole window in one pair of nested hardware loops) and lo == 0; with out_c % 4 == 3 the last
 * 3 channels of the interior run as 3-channel x 4-pixel blocks (Xpulp), as fast per MAC. */
void d2d_conv2d_u8_s8(const d2d_tile_geom_t *g, const uint8_t *in, const int8_t *w,
                      const d2d_requant_t *rq, void *out, int core_id, int n_cores);
void d2d_conv2d_s8_s8(const d2d_tile_geom_t *g, const int8_t *in, const int8_t *w,
                      const d2d_requant_t *rq, void *out, int core_id, int n_cores);

/* Pointwise conv (kh == kw == 1; any stride and padding). The same implementation as
 * d2d_conv2d_* (a 1x1 window is one segment of in_c bytes); its own name keeps the layer kind
 * visible in generated code. */
void d2d_conv1x1_u8_s8(const d2d_tile_geom_t *g, const uint8_t *in, const int8_t *w,
                       const d2d_requant_t *rq, void *out, int core_id, int n_cores);
void d2d_conv1x1_s8_s8(const d2d_tile_geom_t *g, const int8_t *in, const int8_t *w,
                       const d2d_requant_t *rq, void *out, int core_id, int n_cores);

/* Single-input-channel conv (in_c == 1, e.g. FCNN layer 1, 3x3 1 -> 8 on the grey image):
 * 3x3 stride 1 holds a channel's 9 weights (times kappa) in registers and slides along each
 * output row, loading each input column once (Xpulp: every window row is one word against a
 * packed weight word, 4 pixels a pass through a hardware loop over the channels, tiles at least
 * 4 columns wide); other shapes run d2d_conv2d_*. Split over output rows. */
void d2d_conv2d_c1_u8_s8(const d2d_tile_geom_t *g, const uint8_t *in, const int8_t *w,
                         const d2d_requant_t *rq, void *out, int core_id, int n_cores);
void d2d_conv2d_c1_s8_s8(const d2d_tile_geom_t *g, const int8_t *in, const int8_t *w,
                         const d2d_requant_t *rq, void *out, int core_id, int n_cores);

/* Depthwise conv: weights int8 [out_c][kh][kw]; in_c == out_c (the tile's channels).
 * 3x3 stride 1 slides like d2d_conv2d_c1_*; other shapes are a bounds-checked direct loop.
 * Split over output rows. */
void d2d_dwconv2d_u8_s8(const d2d_tile_geom_t *g, const uint8_t *in, const int8_t *w,
                        const d2d_requant_t *rq, void *out, int core_id, int n_cores);
void d2d_dwconv2d_s8_s8(const d2d_tile_geom_t *g, const int8_t *in, const int8_t *w,
                        const d2d_requant_t *rq, void *out, int core_id, int n_cores);

/* ---- pooling (in_c == out_c; split over output pixels) ---------------------------------- */

/* Max over the window; padding never wins (it is the type minimum). Output has the input's
 * type and scale (no requantization). out: out_h*out_w*out_c bytes of the same type. */
void d2d_maxpool_u8(const d2d_tile_geom_t *g, const uint8_t *in, uint8_t *out, int core_id, int n_cores);
void d2d_maxpool_s8(const d2d_tile_geom_t *g, const int8_t *in, int8_t *out, int core_id, int n_cores);

/* Average pool: acc = window sum (zero padding counted), then requantized per channel with rq
 * (the 1/(kh*kw) lives in kappa). Global average pool = kernel of the whole input. */
void d2d_avgpool_u8(const d2d_tile_geom_t *g, const uint8_t *in, const d2d_requant_t *rq,
                    void *out, int core_id, int n_cores);
void d2d_avgpool_s8(const d2d_tile_geom_t *g, const int8_t *in, const d2d_requant_t *rq,
                    void *out, int core_id, int n_cores);

/* ---- residual add: out[i] = clamp((kappa0*x0[i] + kappa1*x1[i] + lambda) >> shift, lo, hi),
 * i < n; x0, x1, out are the same tile (any shape, HWC contiguous, n bytes each). Split over
 * contiguous element ranges. */
void d2d_add_u8_u8(const uint8_t *x0, const uint8_t *x1, void *out, uint32_t n,
                   const d2d_add_params_t *p, int core_id, int n_cores);
void d2d_add_u8_s8(const uint8_t *x0, const int8_t *x1, void *out, uint32_t n,
                   const d2d_add_params_t *p, int core_id, int n_cores);
void d2d_add_s8_u8(const int8_t *x0, const uint8_t *x1, void *out, uint32_t n,
                   const d2d_add_params_t *p, int core_id, int n_cores);
void d2d_add_s8_s8(const int8_t *x0, const int8_t *x1, void *out, uint32_t n,
                   const d2d_add_params_t *p, int core_id, int n_cores);

/* ---- linear: acc[co] = sum_k in[k] * w[co][k], k < in_n (the HWC-flattened input),
 * co < out_c (the tile's output channels; w at the tile's first row, rows of in_n bytes).
 * out: out_c bytes. Split over output channels. */
void d2d_linear_u8_s8(const uint8_t *in, uint32_t in_n, const int8_t *w, const d2d_requant_t *rq,
                      uint32_t out_c, void *out, int core_id, int n_cores);
void d2d_linear_s8_s8(const int8_t *in, uint32_t in_n, const int8_t *w, const d2d_requant_t *rq,
                      uint32_t out_c, void *out, int core_id, int n_cores);

/* ---- decode (FCNN head, ir.py `decode`): maps int8 [h][w][3] (position, depth, LED logits);
 * lut uint8 [3][256], lut[k*256 + q + 128] = 255*sigmoid; d_max_mm > 0, cell_px >= 1.
 * out[0] = u (pixels * 256), out[1] = v (pixels * 256), out[2] = depth (mm),
 * out[3] = LED (probability * 255). When the position map sums to 0, every cell weighs 1
 * (map centre, mean depth, mean LED).
 * Work split: each core sums a contiguous range of cells (int32 within segments of a row,
 * int64 per core) into sums[core_id]; then d2d_barrier(); then core n_cores - 1 adds the
 * n_cores shares and writes out[4]. The one kernel with a barrier inside: called with the core
 * ids one after the other in increasing order (host/rv32, where the barrier is a no-op) or
 * concurrently (GAP8), it gives the same result. sums: n_cores entries of work memory (the
 * layer's L1 scratch, kernel_select.scratch_bytes = n_cores * sizeof(d2d_decode_sums_t)). */
typedef struct d2d_decode_sums {
    int64_t s;      /* sum P (position weights) */
    int64_t pj, pi; /* sum P * column index, sum P * row index */
    int64_t pd, pl; /* sum P * D (depth), sum P * L (LED) */
    int64_t d, l;   /* sum D, sum L (the S == 0 fallback) */
} d2d_decode_sums_t;

void d2d_decode_s8(const int8_t *maps, uint32_t h, uint32_t w, const uint8_t *lut, int32_t d_max_mm,
                   int32_t cell_px, d2d_decode_sums_t *sums, int32_t out[4], int core_id, int n_cores);

/* ---- d2d_zero_pad_hwc: the zero padding of a tile's input in L1 ---------------------------
 * x: [pad_top + in_h + pad_bottom][pad_left + in_w + pad_right][in_c] bytes, g's input tile at
 * row pad_top, column pad_left (the tile loop's DMA landed it there, d2d_exec.c, with whatever
 * bytes in the padding: the pixels beyond the tile's edge); sets the padding rows and the
 * padding columns of every tile row to 0 (the zero of uint8 and of int8 alike) and leaves the
 * tile's bytes. in_c a multiple of 4, x 4-byte aligned (it stores words). Work split: the rows
 * in contiguous runs (d2d_split); the cores write disjoint rows, so the call needs no barrier,
 * but the kernel that reads x must run after every core's call (the tile loop forks it apart). */
void d2d_zero_pad_hwc(const d2d_tile_geom_t *g, uint8_t *x, int core_id, int n_cores);

#ifdef __cplusplus
}
#endif

#endif /* D2D_KERNELS_H */
