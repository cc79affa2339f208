/* d2d_exec.h -- the generic tile loop every generated layer runs (copied verbatim by codegen).
 *
 * A layer is data: a table of tile shapes (kernel geometry + DMA descriptors), a table of
 * tiles (L2 offsets, flags), its L1 layout, its constants and the kernel wrapper to fork. All of it is computed by d2d_deploy/codegen in
 * Python; this loop only follows it:
 *   load tile 0; for each tile i: wait for tile i's loads, wait for the store that last
 *   used tile i's output slot; double-buffered: start the prefetch of tile i+1 and the store
 *   of tile i-1, compute tile i on n_cores (the transfers run meanwhile); single-buffered:
 *   compute tile i, start storing tile i, start loading tile i+1. A layer that lands padded
 *   (the convs that pad their input) lands a padded tile's input in L1 with room for its
 *   padding and forks d2d_call_zero_pad, which zeroes that padding, before the tile's compute.
 * A tile loads its input / weights only when its flags say so: slots already holding the
 * right data are reused (the planner's DMA reuse rule).
 */
#ifndef D2D_EXEC_H
#define D2D_EXEC_H

#include <stdint.h>

#include "d2d_kernels.h"
#include "d2d_runtime.h"

/* One L2<->L1 copy at an L2 byte offset given by the tile: n_outer 2D copies of `count` chunks
 * of `chunk` bytes; chunk k of copy o is at L2 byte offset + o*outer_stride + k*stride, in L1
 * at (o*count + k)*chunk. count == 1 is a 1D copy. */
typedef struct d2d_xfer {
    uint32_t n_outer, outer_stride, count, chunk, stride;
} d2d_xfer_t;

/* What the tiles of one shape share (d2d_deploy/codegen/tile_table.py): a layer's interior
 * tiles have one shape, its edge tiles a few more. */
typedef struct d2d_tile_shape {
    d2d_tile_geom_t g;     /* kernel geometry */
    d2d_xfer_t xin;        /* input (both inputs of an add: same geometry) */
    d2d_xfer_t xout;
} d2d_tile_shape_t;

/* One tile, 12 B. shape_flags: bits 0..11 the index into the layer's shapes; bit 12 in_slot
 * (L1 slot holding the input), 13 load_in (DMA the input there first), 14 w_slot (slot of
 * the weights + kappa/lambda (+ LUT)), 15 load_params (DMA them first). The output slot is
 * the tile index modulo the layer's buffers. */
typedef struct d2d_tile {
    uint32_t xin_off;      /* L2 byte offset of the input copy in the input tensor(s) */
    uint32_t xout_off;     /* L2 byte offset of the output copy in the output tensor */
    uint16_t c0;           /* first output channel (weights / kappa / lambda row) */
    uint16_t shape_flags;
} d2d_tile_t;

#define D2D_TILE_SHAPE(t) ((t)->shape_flags & 0x0FFFu)
#define D2D_TILE_IN_SLOT(t) (((t)->shape_flags >> 12) & 1u)
#define D2D_TILE_LOAD_IN(t) (((t)->shape_flags >> 13) & 1u)
#define D2D_TILE_W_SLOT(t) (((t)->shape_flags >> 14) & 1u)
#define D2D_TILE_LOAD_PARAMS(t) (((t)->shape_flags >> 15) & 1u)

/* L1 byte offsets from the layer's L1 block, per slot; total = the block's bytes (the plan's
 * L1Usage incl. any kernel scratch, each buffer rounded up to 4 bytes). */
typedef struct d2d_l1_layout {
    uint32_t kl[2], w[2], x0[2], x1[2], y[2], total;
} d2d_l1_layout_t;

typedef struct d2d_layer {
    const char *name;
    const d2d_tile_shape_t *shapes;
    const d2d_tile_t *tiles;
    uint32_t n_tiles;
    uint8_t buffers;          /* 2: prefetch the next tile while computing (double buffering) */
    uint8_t n_cores;          /* cores to fork for the compute */
    uint8_t n_inputs;         /* 2 for add */
    uint8_t in_tensor[2], out_tensor;
    uint16_t l1_scratch;      /* L1 offset of the kernel's work memory (decode's per-core sums) in
                                 the layer's block, after the slots (< 64 KiB: L1; it fills the
                                 padding before l1, so sizeof(d2d_layer_t) is unchanged) */
    d2d_l1_layout_t l1;
    const int8_t *weight;     /* [Cout][w_row] (decode: NULL) */
    uint32_t w_row;           /* bytes of one output channel's weights */
    const int32_t *kappa, *lambda;
    const uint8_t *lut;       /* decode: [3][256] */
    uint32_t lut_bytes;
    int32_t shift, lo, hi;
    d2d_add_params_t add;     /* add only */
    int32_t d_max_mm, cell_px; /* decode only */
    void (*kernel)(void *call); /* d2d_call_* wrapper, forked on n_cores */
    uint8_t lands_padded;       /* 1 (a d2d_call_padded_* kernel): a tile with padding lands its
                                   input in the padded layout (d2d_exec.c land_side_padded) and
                                   d2d_call_zero_pad is forked before kernel; 0: tiles land as
                                   they are (last: with its 3 B of padding the struct is 144 B on
                                   ilp32, tile_table.LAYER_BYTES) */
} d2d_layer_t;

/* What a kernel wrapper receives (same for every core of the fork). */
typedef struct d2d_call {
    const d2d_layer_t *layer;
    const d2d_tile_geom_t *g; /* the tile's kernel geometry */
    d2d_requant_t rq;
    const void *x0, *x1;
    const int8_t *w;
    const uint8_t *lut;
    void *y;
    void *scratch; /* the kernel's L1 work memory (decode: the per-core sums), 4-byte aligned */
} d2d_call_t;

/* Retired instructions (rv32) / cycles (GAP8) of one layer in the last run. */
typedef struct d2d_layer_perf {
    uint32_t total;  /* the whole layer: tile loop, DMA, kernels */
    uint32_t kernel; /* inside the compute forks */
    uint32_t dma;    /* inside the DMA calls (rv32: the memcpy emulation) */
} d2d_layer_perf_t;

/* Run one layer; tensors[i] is the L2 address of tensor i. Returns 0, or -1 if L1 is short. */
int d2d_exec_layer(const d2d_layer_t *layer, uint8_t *const *tensors, d2d_layer_perf_t *perf);
/* Run tiles [first, end) of a layer only (a row group of a layer with tensors in L3, network.c);
 * tile `first` must have its load flags set (codegen sets them at every group start). */
int d2d_exec_tiles(const d2d_layer_t *layer, uint8_t *const *tensors, uint32_t first, uint32_t end,
                   d2d_layer_perf_t *perf);

/* Kernel wrappers: d2d_call_X forks kernel d2d_X of d2d_kernels.h (chosen per layer by codegen). */
void d2d_call_conv2d_u8_s8(void *call);
void d2d_call_conv2d_s8_s8(void *call);
void d2d_call_conv1x1_u8_s8(void *call);
void d2d_call_conv1x1_s8_s8(void *call);
void d2d_call_conv2d_c1_u8_s8(void *call);
void d2d_call_conv2d_c1_s8_s8(void *call);
void d2d_call_dwconv2d_u8_s8(void *call);
void d2d_call_dwconv2d_s8_s8(void *call);
void d2d_call_maxpool_u8(void *call);
void d2d_call_maxpool_s8(void *call);
void d2d_call_avgpool_u8(void *call);
void d2d_call_avgpool_s8(void *call);
void d2d_call_add_u8_u8(void *call);
void d2d_call_add_u8_s8(void *call);
void d2d_call_add_s8_u8(void *call);
void d2d_call_add_s8_s8(void *call);
void d2d_call_linear_u8_s8(void *call);
void d2d_call_linear_s8_s8(void *call);
void d2d_call_decode_s8(void *call);
/* Conv layers that pad their input (kernel_select.py pads_input): a padded tile's input lands
 * in L1 at its place in the padded layout (d2d_layer_t.lands_padded), d2d_call_zero_pad zeroes
 * the padding (d2d_zero_pad_hwc); the
 * kernel wrapper then runs d2d_conv2d_* on it as an unpadded tile (on a tile without padding:
 * on the input as it is). */
void d2d_call_zero_pad(void *call);
void d2d_call_padded_conv2d_u8_s8(void *call);
void d2d_call_padded_conv2d_s8_s8(void *call);

#endif /* D2D_EXEC_H */
