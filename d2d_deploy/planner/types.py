"""The plan: what the planner decides and codegen obeys (serialized as plan.json).

Geometry conventions (all ranges half-open [start, stop), in elements of HWC tensors):
  A Tile covers output rows out_h, columns out_w, channels out_c of a layer's output.
  The input tile is rows in_h, columns in_w, channels in_c of the layer's (first) input,
  clipped to the tensor; `pad` = (top, left, bottom, right) zero rows/columns the kernel
  must imagine around that input tile (non-zero only where the tile touches the tensor's
  padded border). For conv/linear in_c is all input channels; for dwconv/pool/add
  in_c == out_c. For add, both inputs use the same tile. Linear tiles split C_out only.
  The L1 input buffer holds the unpadded input tile, HWC contiguous
  ((in_h1-in_h0) x (in_w1-in_w0) x (in_c1-in_c0) bytes); the output buffer the output tile,
  HWC contiguous; the weight buffer rows out_c of the layer's weight (contiguous in the
  [Cout][kh][kw][Cin] layout); the kappa/lambda buffer 2 x 4 bytes per output channel.
  `tiles` is in execution order.

L1 bytes of a layer = buffers * (in + out + weights + kappa_lambda) + scratch, with buffers =
2 when double-buffered, else 1, each term the maximum over the layer's tiles. This one
formula (planner.l1.l1_usage) sizes the generated C's L1 buffers too.
Each term is rounded up to a multiple of 4 bytes (L1 buffers are word-aligned; add: each of
its two inputs is rounded, in_bytes = 2 x that), so codegen's aligned layout is exactly it.
A layer with a single tile is never double-buffered (buffers = 1: nothing to prefetch).
kappa_lambda_bytes is 0 for maxpool (no requant) and add (its three constants are scalars).
Decode is one tile; its int32[4] output counts as a 1x1x4 tile (out_c = (0, 4), 16 bytes) and
its weight buffer holds the 3 x 256 B sigmoid LUTs.

DMA reuse (LayerPlan.dma_bytes assumes it; always reloading is also correct, only slower):
a tile loads its input only if its input ranges differ from the previous tile's, and its
weights + kappa/lambda only if its out_c range differs from the previous tile's. `order`
says how the tiles were enumerated: "hwc" (channel tiles innermost) or "chw" (outermost).

L2 (see planner/l2.py): one address space from the start of the planned region: the
activation arena [0, l2_arena_bytes) holds kind "input" (input_frame.0/.1, the camera double
buffer; the graph's input tensor is whichever frame is current) and kind "activation" (every
layer output, by tensor name); after it the resident weights, kind "weights", one buffer per
array named "<layer>.weight" | ".kappa" | ".lambda" | ".kappa2" | ".lut" (codegen may emit
these as const arrays instead). l2_used = code reserve + arena + weights + tile tables.

L3 (planner/l3.py; the AI-deck's HyperRAM, target l3.hyperram_bytes). Rule zero: a network whose
L2 plan fits (target l2.total_bytes, `--l2` overrides it) gets exactly today's plan and the
neutral defaults below (params_home "l2", -1, 0, [], {}). Otherwise:
- Streamed params. A layer's params = the arrays of l2.weight_arrays(layer) in that order
  (weight | kappa | lambda | kappa2 | lut, as the layer has them), each padded to 4 bytes,
  packed contiguously (params_bytes = that sum; filled for EVERY layer with params, in L2 or
  not). Layers with params_home "l3" have their packed params at params_l3_offset in L3 (the L3
  image, l3_image.bin: byte 0 = L3 address 0) and no "weights" L2Buffers; they run from L2
  stream buffer "l3_stream.<params_slot>" (kind "l3_stream", two slots .0/.1, each as large as
  the largest params_bytes using it, live the whole frame; a slot no layer uses has no buffer).
  Slots need not alternate (the planner picks the assignment whose copies hide best). The
  L3->L2 copy into the slot is issued right before layer params_issue_before runs (<= own
  index; == own index: not hidden) and waited for right before the layer itself runs. Guarantee: no layer running in
  [params_issue_before, own index) reads that slot, and no other streamed layer's copy into
  the same slot is in flight meanwhile (issue windows of one slot never overlap).
- Activation spill. An L3-resident activation tensor has no arena L2Buffer: it is an
  L3Buffer(kind "activation") after the params image. Every layer reading or writing one has
  row_groups: [{"out_h": [r0, r1], "in_h": [a, b], "tiles": [t0, t1]}, ...]: output rows
  [r0, r1) are produced by tiles [t0, t1) of `tiles` (contiguous, in execution order, each tile
  in exactly one group; groups in order, covering all output rows), reading only input rows
  [a, b) (clipped, halos included) of every L3-resident input. Each such tensor T has two
  stage buffers "stage.<T>.0/.1" (kind "l3_stage", rows x W x C bytes of the largest row
  range any group moves, live over the layers that use them); group g uses slot g % 2
  (L3_CONTRACT.md "Row-group execution"). The tile tables keep ABSOLUTE offsets.
- l3_est of a layer (ESTIMATE, planner/l3_cost.py): l3_bytes moved L3<->L2 for the layer,
  l3_cycles, hidden (bool: the copy overlaps earlier compute fully), exposed_cycles (added to
  est["cycles"]). NetworkPlan: l3_buffers (params, then activations; offsets in L3 bytes),
  l3_capacity (target l3.hyperram_bytes, 0 when L3 is unused), l3_used, l3_image_bytes (the
  params part = size of l3_image.bin).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

Range = tuple[int, int]


@dataclass(frozen=True)
class Tile:
    out_h: Range
    out_w: Range
    out_c: Range
    in_h: Range
    in_w: Range
    in_c: Range
    pad: tuple[int, int, int, int]


@dataclass
class L1Usage:
    in_bytes: int  # per buffer (x2 inputs for add)
    out_bytes: int
    weight_bytes: int
    kappa_lambda_bytes: int
    scratch_bytes: int  # im2col etc., from the kernel's scratch-size function; not double-buffered
    buffers: int  # 2 = double-buffered, 1 = single

    @property
    def total(self) -> int:
        return self.buffers * (self.in_bytes + self.out_bytes + self.weight_bytes + self.kappa_lambda_bytes) + self.scratch_bytes


@dataclass
class LayerPlan:
    name: str
    op: str
    tile_shape: tuple[int, int, int]  # (th, tw, tc) of a full (non-edge) output tile
    tiles: list[Tile]
    l1: L1Usage
    dma_bytes: int  # L2<->L1 bytes moved for the whole layer (in + out + weights + kappa/lambda)
    est: dict[str, Any] = field(default_factory=dict)  # cost-model estimate: cycles, mac_per_cycle, ...
    order: str = "hwc"  # tile enumeration: "hwc" channel tiles innermost, "chw" outermost
    params_home: str = "l2"  # "l2" (resident const arrays) | "l3" (streamed through an l3_stream slot)
    params_l3_offset: int = -1  # byte offset of the packed params in L3 (params_home == "l3")
    params_bytes: int = 0  # bytes of the packed params (each array padded to 4 B); every layer with params
    params_slot: int = -1  # L2 buffer "l3_stream.<slot>" holding the params while the layer runs
    params_issue_before: int = -1  # layer index before whose run the L3->L2 copy is issued (<= own index)
    row_groups: list[dict] = field(default_factory=list)  # {"out_h": [r0, r1], "in_h": [a, b], "tiles": [t0, t1]}
    l3_est: dict[str, Any] = field(default_factory=dict)  # l3_bytes, l3_cycles, hidden, exposed_cycles (ESTIMATE)


@dataclass
class L2Buffer:
    name: str  # tensor name, "<layer>.<array>", "input_frame.1", "l3_stream.0", "stage.<tensor>.1"
    kind: str  # "activation" | "weights" | "input" | "l3_stream" | "l3_stage"
    offset: int  # bytes from the start of the L2 arena
    size: int
    first: int  # index of the first layer that writes/reads it (-1 = before the network)
    last: int  # index of the last layer that reads it


@dataclass
class L3Buffer:
    name: str  # "<layer>.params" (kind "params") or the tensor name (kind "activation")
    kind: str  # "params" | "activation"
    offset: int  # bytes from L3 address 0 (params: = offset in l3_image.bin)
    size: int


@dataclass
class NetworkPlan:
    target: dict[str, Any]  # the resolved target description (after CLI overrides)
    layers: list[LayerPlan]
    l2_buffers: list[L2Buffer]
    l2_capacity: int
    l2_used: int  # bytes: arena + weights + tile tables + code reserve (ESTIMATE)
    l2_lower_bound: int
    est: dict[str, Any] = field(default_factory=dict)
    graph: str = ""  # IntGraph.name the plan was made for
    l2_code_reserve: int = 0  # bytes
    l2_weights_bytes: int = 0
    l2_arena_bytes: int = 0  # activation arena incl. the two input frames
    l2_peak_layer: str = ""  # layer with the most live activation bytes
    l2_tables_bytes: int = 0  # the C tile tables (codegen/tile_table.py)
    l3_buffers: list[L3Buffer] = field(default_factory=list)
    l3_capacity: int = 0  # bytes of L3 (target l3.hyperram_bytes) when L3 is used, else 0
    l3_used: int = 0  # bytes: params image + L3-resident activations
    l3_image_bytes: int = 0  # bytes of the params image (l3_image.bin)

    def layer(self, name: str) -> LayerPlan:
        return next(lp for lp in self.layers if lp.name == name)

    def to_dict(self) -> dict:
        return asdict(self)
