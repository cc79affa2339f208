"""The L3 part of a generated project: the L3 image and the schedule of the streamed params.

A layer whose plan says params_home == "l3" (planner/types.py; the L3 contract of issue 12)
has no const arrays in weights.c. Its params -- the arrays of planner/l2.py::weight_arrays in
that order, each padded to 4 bytes -- are packed at params_l3_offset of the L3 image
(`l3_image.bin`, L3 address 0 = byte 0), and network.c copies them into the L2 stream slot
`l3_stream.<params_slot>` (an L2Buffer of the plan, inside the arena): issued right before
layer params_issue_before runs, waited for right before the layer itself runs; the layer then
runs with its weight / kappa / lambda / LUT pointers aimed into that slot. Host and rv32 link
the image into the program (l3_image.c, `.incbin`, section .d2d_l3_image, which is L3, not
L2); pmsis reads the same file from flash (backends/pmsis/d2d_l3_pmsis.c).

`l3_project(graph, plan, srcs)` checks the plan's L3 fields against the graph (offsets,
sizes, slots, the issue order) and returns None for a plan without L3 (so a network that fits
in L2 generates exactly what it did before L3 existed) or an L3Project. Row groups (spilled
activations) are refused: codegen does not implement them yet.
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
class L3Project:
    streams: list[Stream]
    image: bytes
    l3_bytes: int  # the L3 the program uses (image + spilled activations)


def _layer_l3(lp) -> dict:
    # the contract's neutral defaults stand for plans made before planner/types.py had the fields
    return {"home": getattr(lp, "params_home", "l2"), "offset": getattr(lp, "params_l3_offset", -1),
            "bytes": getattr(lp, "params_bytes", 0), "slot": getattr(lp, "params_slot", -1),
            "issue_before": getattr(lp, "params_issue_before", -1), "row_groups": getattr(lp, "row_groups", [])}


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


def l3_project(graph, plan: NetworkPlan, srcs) -> L3Project | None:
    fields = [_layer_l3(lp) for lp in plan.layers]
    if all(f["home"] == "l2" and not f["row_groups"] for f in fields):
        return None
    slots = {b.name: b for b in plan.l2_buffers if b.kind == "l3_stream"}
    image = bytearray()
    streams, placed = [], []
    for src, f in zip(srcs, fields):
        layer = src.layer
        if f["row_groups"]:
            raise _plan_error(layer, "has row groups (activations spilled to L3), which codegen does not implement yet")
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
    l3_bytes = max(len(image), int(getattr(plan, "l3_used", 0)))
    capacity = int(getattr(plan, "l3_capacity", 0)) or l3_bytes
    if l3_bytes > capacity:
        raise D2DError(f"plan: L3 image of {l3_bytes} B exceeds the L3 capacity {capacity} B; re-plan for this model")
    return L3Project(streams, bytes(image), l3_bytes)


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
