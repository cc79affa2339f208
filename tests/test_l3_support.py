"""Helpers for tests/test_l3_*.py (no tests here): L3-streaming plans built IN THE TEST.

TEST-BUILT PLANS: until the planner's L3 placement (branch l3plan, planner/) is merged, these
plans are made here from an ordinary L2 plan (planned with a large --l2 so that every layer
gets its L2 tiling) by filling the L3 contract's fields by hand: the chosen layers' params go
to L3 back to back, alternate between the stream slots l3_stream.0/.1 (new L2 buffers after
the arena), and are issued before the previous streamed layer runs (the first one before
layer 0), which keeps every slot free from issue to wait. Replace with the real planner once
it lands.
"""
from __future__ import annotations

from d2d_deploy.codegen.l3 import packed_params
from d2d_deploy.planner.plan import plan_network
from d2d_deploy.planner.types import L2Buffer, NetworkPlan
from d2d_deploy.targets import load_target

PLANNING_L2 = 64 * 1024 * 1024  # bytes: room for any test network's L2 tiling


def stream_plan(graph, overrides: dict | None = None, min_bytes: int = 1) -> NetworkPlan:
    """The L2 plan of `graph`, with the params of every layer of >= min_bytes streamed from L3."""
    plan = plan_network(graph, load_target("gap8", {"l2": PLANNING_L2, **(overrides or {})}))
    arena_end = max(b.offset + b.size for b in plan.l2_buffers if b.kind in ("activation", "input"))
    offset, streamed, slot_bytes = 0, [], [0, 0]
    for i, (layer, lp) in enumerate(zip(graph.layers, plan.layers)):
        data, _ = packed_params(graph, layer)
        lp.params_home, lp.params_bytes = "l2", len(data)
        lp.params_l3_offset = lp.params_slot = lp.params_issue_before = -1
        lp.row_groups = []
        if len(data) < max(1, min_bytes):
            continue
        slot = len(streamed) % 2
        lp.params_home, lp.params_l3_offset, lp.params_slot = "l3", offset, slot
        lp.params_issue_before = streamed[-1] if streamed else 0
        slot_bytes[slot] = max(slot_bytes[slot], len(data))
        offset += len(data)
        streamed.append(i)
    base = (arena_end + 3) // 4 * 4
    for slot, size in enumerate(slot_bytes):
        if size:
            plan.l2_buffers.append(L2Buffer(f"l3_stream.{slot}", "l3_stream", base, size, -1, len(graph.layers)))
            base += (size + 3) // 4 * 4
    plan.l3_used = plan.l3_image_bytes = offset
    plan.l3_capacity = 8 * 1024 * 1024
    return plan
