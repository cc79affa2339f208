"""The L3 part of a generated project: the L3 image and the schedule of the streamed params.

A layer whose plan says params_home == "l3" (planner/types.py; the L3 contract of issue 12)
has no const arrays in weights.c. Its params -- the arrays of planner/l2.py::weight_arrays in
that order, each padded to 4 bytes -- are packed at params_l3_offset of the L3 image
(`l3_image.bin`, L3 address 0 = byte 0), and network.c copies them into the L2 stream slot
`l3_stream.<params_slot>` (an L2Buffer of the plan, inside the arena): issued right before
layer params_issue_before runs, waited for right before the layer itself runs; the layer then
runs with its weight / kappa / lambda / LUT pointers aimed into that slot. Host and rv32 link
the image into the program (l3_image.c, `.incbin`, section .d2d_l3_image, which is L3, not
L2); pmsis reads the same file from flash (backends/pmsis/d2d_runtime_pmsis.c).

A tensor spilled to L3 (an L3Buffer of kind "activation") has no L2 buffer; every layer
reading or writing it runs in row groups (the contract's "Row-group execution"): network.c
loads group g's input rows of each spilled input into its stage slot g % 2 (group g+1's load
issued before group g computes), rebinds the tensor's base so the tile table's absolute
offsets land in the stage (base = stage - first row * row bytes), runs tiles [t0, t1) of the
ordinary tile loop (d2d_exec_tiles), and stores a spilled output's rows from its stage slot
to L3 (the store of group g-2 waited before group g writes that slot; all before the layer
ends). For the per-layer dumps a spilled output is read back from L3 (host/rv32 only).

`l3_project(graph, plan, srcs, tensor_index)` checks the plan's L3 fields against the graph
(offsets, sizes, slots, the issue order, the groups' tiles and rows against the stage
buffers) and returns None for a plan without L3 (so a network that fits in L2 generates
exactly what it did before L3 existed) or an L3Project.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from d2d_deploy.errors import D2DError
from d2d_deploy.planner.l2 import weight_arrays
from d2d_deploy.planner.types import NetworkPlan

IMAGE_FILE = "l3_image.bin"
IMAGE_SECTION = ".d2d_l3_image"  # program_image.py: not L2
SLOT_PREFIX = "l3_stream."
NO_ARRAY = -1  # a field the layer does not have (C: the pointer stays NULL)
_ARRAY_DTYPES = {"weight": ("weight", "<i1"), "kappa": ("kappa", "<i4"), "lambda": ("lambda_", "<i4"),
                 "kappa2": ("kappa2", "<i4"), "lut": ("lut", "u1")}
POINTER_FIELDS = ("weight", "kappa", "lambda", "lut")  # the d2d_layer_t pointers a stream rebinds


@dataclass(frozen=True)
class Stream:
    """One streamed layer's copy: L3 [l3_addr, +bytes) -> arena [slot_offset, +bytes)."""

    layer: int
    issue_before: int
    l3_addr: int
    bytes: int
    slot: int
    slot_offset: int
    fields: dict[str, int]  # POINTER_FIELDS -> byte offset inside the packed params, or NO_ARRAY


@dataclass(frozen=True)
class SpillSide:
    """A spilled tensor as one row-group layer reads or writes it."""

    tensor: int  # index in network.c's tensor table
    l3_addr: int
    row_bytes: int  # bytes of one H row (W x C elements)
    stage: tuple[int, int]  # arena offsets of stage.<tensor>.0/.1


@dataclass(frozen=True)
class RowLayer:
    layer: int
    groups: list[tuple[int, int, int, int, int, int]]  # out rows r0, r1; input rows a, b; tiles t0, t1
    inputs: tuple[SpillSide | None, SpillSide | None]  # per input of the layer (add: 2), None = in L2
    output: SpillSide | None


@dataclass(frozen=True)
class L3Project:
    streams: list[Stream]
    image: bytes
    l3_bytes: int  # the L3 the program uses (image + spilled activations)
    row_layers: list[RowLayer]
    spilled: list[int]  # tensor indices of the spilled tensors
    readback_bytes: int  # the largest spilled tensor (host/rv32 read it back for the layer dumps)


def spilled_tensors(plan: NetworkPlan) -> dict:
    """Tensor name -> its L3Buffer, for the activations the plan keeps in L3."""
    return {b.name: b for b in plan.l3_buffers if b.kind == "activation"}


def _layer_l3(lp) -> dict:
    return {"home": lp.params_home, "offset": lp.params_l3_offset, "bytes": lp.params_bytes, "slot": lp.params_slot,
            "issue_before": lp.params_issue_before, "row_groups": lp.row_groups}


def packed_params(graph, layer) -> tuple[bytes, dict[str, int]]:
    """A layer's params as the contract packs them, and where each array starts in them."""
    out, fields = bytearray(), {}
    for full_name, size in weight_arrays(graph, layer):
        name = full_name[len(layer.name) + 1:]
        attr, dtype = _ARRAY_DTYPES[name]
        raw = np.ascontiguousarray(np.asarray(getattr(layer, attr)).reshape(-1)[:size // np.dtype(dtype).itemsize],
                                   dtype=dtype).tobytes()
        if len(raw) != size:
            raise D2DError(f"layer '{layer.name}': its {name} has {len(raw)} B, the plan's params count {size} B")
        fields[name] = len(out)
        out += raw + bytes(-len(raw) % 4)
    return bytes(out), fields


def _plan_error(layer, what: str) -> D2DError:
    return D2DError(f"plan: layer '{layer.name}': {what}; re-plan for this model")


def l3_project(graph, plan: NetworkPlan, srcs, tensor_index: dict[str, int]) -> L3Project | None:
    fields = [_layer_l3(lp) for lp in plan.layers]
    if all(f["home"] == "l2" and not f["row_groups"] for f in fields):
        return None
    slots = {b.name: b for b in plan.l2_buffers if b.kind == "l3_stream"}
    image = bytearray()
    streams, placed = [], []
    for src, f in zip(srcs, fields):
        layer = src.layer
        if f["home"] == "l2":
            continue
        if f["home"] != "l3":
            raise _plan_error(layer, f"params_home '{f['home']}', expected 'l2' or 'l3'")
        data, offsets = packed_params(graph, layer)
        if f["bytes"] != len(data) or f["offset"] < 0 or f["offset"] % 4:
            raise _plan_error(layer, f"params_bytes {f['bytes']} / params_l3_offset {f['offset']}: its packed params "
                                     f"are {len(data)} B at a 4-byte aligned offset")
        slot = slots.get(f"{SLOT_PREFIX}{f['slot']}")
        if slot is None or slot.size < len(data):
            raise _plan_error(layer, f"params_slot {f['slot']}: no L2 buffer {SLOT_PREFIX}{f['slot']} of >= {len(data)} B")
        if not 0 <= f["issue_before"] <= src.index:
            raise _plan_error(layer, f"params_issue_before {f['issue_before']} outside 0..{src.index}")
        end = f["offset"] + len(data)
        if len(image) < end:
            image += bytes(end - len(image))
        if any(f["offset"] < b and a < end for a, b in placed):
            raise _plan_error(layer, f"its params at L3 [{f['offset']}, {end}) overlap another layer's")
        placed.append((f["offset"], end))
        image[f["offset"]:end] = data
        streams.append(Stream(src.index, f["issue_before"], f["offset"], len(data), f["slot"], slot.offset,
                              {name: offsets.get(name, NO_ARRAY) for name in POINTER_FIELDS}))
    _check_slot_reuse(graph, streams)
    spilled = spilled_tensors(plan)
    row_layers = [_row_layer(graph, plan, src, spilled, tensor_index) for src, f in zip(srcs, fields) if f["row_groups"]]
    if graph.input in spilled:
        raise D2DError(f"plan: the network input '{graph.input}' is in L3; the camera frames must be in L2")
    for name in spilled:
        if not any(name == graph.layers[r.layer].output for r in row_layers):
            raise D2DError(f"plan: tensor '{name}' is in L3 but no layer with row groups writes it; re-plan for this model")
    l3_bytes = max([len(image), plan.l3_used] + [b.offset + b.size for b in spilled.values()])
    capacity = plan.l3_capacity or l3_bytes
    if l3_bytes > capacity:
        raise D2DError(f"plan: L3 image of {l3_bytes} B exceeds the L3 capacity {capacity} B; re-plan for this model")
    return L3Project(streams, bytes(image), l3_bytes, row_layers, sorted(tensor_index[n] for n in spilled),
                     max([b.size for b in spilled.values()] + [0]))


def _spill_side(graph, plan, layer, name: str, spilled, tensor_index, rows_needed: int) -> SpillSide:
    info = graph.tensor(name)
    row_bytes = info.nbytes // info.shape[0]
    stages = {b.name: b for b in plan.l2_buffers if b.kind == "l3_stage"}
    slots = [stages.get(f"stage.{name}.{k}") for k in (0, 1)]
    if any(b is None or b.size < rows_needed * row_bytes for b in slots):
        raise _plan_error(layer, f"tensor '{name}' is in L3 but has no stage buffers stage.{name}.0/.1 of >= "
                                 f"{rows_needed * row_bytes} B ({rows_needed} rows of {row_bytes} B)")
    if spilled[name].size < info.nbytes:
        raise _plan_error(layer, f"L3 buffer '{name}' has {spilled[name].size} B, the tensor needs {info.nbytes} B")
    return SpillSide(tensor_index[name], spilled[name].offset, row_bytes, (slots[0].offset, slots[1].offset))


def _row_layer(graph, plan, src, spilled, tensor_index) -> RowLayer:
    """A layer's row groups, checked: contiguous tiles in order, each tile's rows inside its group's."""
    layer, lp = src.layer, src.plan
    groups, next_tile = [], 0
    for g in lp.row_groups:
        (r0, r1), (a, b), (t0, t1) = g["out_h"], g["in_h"], g["tiles"]
        if t0 != next_tile or not t0 < t1 <= len(lp.tiles) or not (0 <= r0 < r1 and 0 <= a < b):
            raise _plan_error(layer, f"row group {g} does not continue the tiles at {next_tile} with rows in order")
        for t in lp.tiles[t0:t1]:
            if not (r0 <= t.out_h[0] and t.out_h[1] <= r1 and a <= t.in_h[0] and t.in_h[1] <= b):
                raise _plan_error(layer, f"row group {g}: a tile has output rows {list(t.out_h)}, input rows {list(t.in_h)}")
        groups.append((r0, r1, a, b, t0, t1))
        next_tile = t1
    if next_tile != len(lp.tiles):
        raise _plan_error(layer, f"row groups cover tiles 0..{next_tile}, the layer has {len(lp.tiles)}")
    in_rows = max(b - a for _, _, a, b, _, _ in groups)
    out_rows = max(r1 - r0 for r0, r1, _, _, _, _ in groups)
    names = list(layer.inputs) + [None] * (2 - len(layer.inputs))
    inputs = tuple(_spill_side(graph, plan, layer, n, spilled, tensor_index, in_rows) if n in spilled else None
                   for n in names)
    output = _spill_side(graph, plan, layer, layer.output, spilled, tensor_index, out_rows) if layer.output in spilled else None
    if output is None and not any(inputs):
        raise _plan_error(layer, "has row groups but none of its tensors is in L3")
    return RowLayer(src.index, groups, inputs, output)


def _check_slot_reuse(graph, streams: list[Stream]) -> None:
    """No copy into a slot is in flight while another layer using that slot runs or is in
    flight itself: [issue_before, layer] intervals of one slot are disjoint (the contract's
    guarantee; the C does not check it on GAP8, so codegen does)."""
    by_slot: dict[int, list[Stream]] = {}
    for s in streams:
        by_slot.setdefault(s.slot, []).append(s)
    for slot, group in by_slot.items():
        group.sort(key=lambda s: s.issue_before)
        for a, b in zip(group, group[1:]):
            if b.issue_before <= a.layer:
                raise _plan_error(graph.layers[b.layer], f"its params are copied into {SLOT_PREFIX}{slot} before layer "
                                                         f"{b.issue_before}, while layer '{graph.layers[a.layer].name}' "
                                                         "still uses that slot")
