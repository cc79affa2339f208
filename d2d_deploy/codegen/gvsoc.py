"""The numbers of the bare-metal GAP8 (GVSoC) build of a generated project (Makefile.gvsoc).

The L1 layout of runtime/backends/gvsoc: the physical TCDM minus the target's L1 total is the
runtime's control block; then the plan's tile budget; then the core stacks of the target file
(core 0's first, at the top), so the build uses exactly the L1 the planner assumed. The
frames of a verify run live in L2 beside the program: as many as fit next to the arena, the
weights and the target's code reserve, at most MAX_FRAMES (verify runs more in several
launches).
"""
from __future__ import annotations

from d2d_deploy.errors import D2DError

GAP8_TCDM_BYTES = 65536  # physical cluster L1 of GAP8 (0x10000000..0x10010000)
MAX_FRAMES = 4


def gvsoc_context(target: dict, arena_bytes: int, const_bytes: int, input_bytes: int) -> dict:
    """Makefile.gvsoc's values: cores, stack sizes, L1 control/heap bytes, frames per launch."""
    l1 = target["l1"]
    cores = int(target["cores"])
    stacks = [int(s) for s in l1["core_stack_bytes"]][:cores]
    if len(set(stacks[1:])) > 1:
        raise D2DError(f"target {target['name']}: l1.core_stack_bytes {stacks}: the GVSoC runtime needs one stack "
                       "size for all cores but core 0")
    ctrl = GAP8_TCDM_BYTES - int(l1["total_bytes"])
    heap = int(l1["tile_budget_bytes"])
    if ctrl < 256:
        raise D2DError(f"target {target['name']}: l1.total_bytes {l1['total_bytes']} leaves {ctrl} B of the "
                       f"{GAP8_TCDM_BYTES} B TCDM for the GVSoC runtime's control block (needs 256)")
    if ctrl + heap + sum(stacks) > GAP8_TCDM_BYTES:
        raise D2DError(f"target {target['name']}: L1 tile budget {heap} B plus the stacks of {cores} core(s) "
                       f"exceed the {GAP8_TCDM_BYTES - ctrl} B of L1")
    free = int(target["l2"]["total_bytes"]) - int(target["l2"]["code_reserve_bytes"]) - arena_bytes - const_bytes
    return {"cores": cores, "stack0": stacks[0], "stack": stacks[1] if len(stacks) > 1 else stacks[0],
            "ctrl_bytes": ctrl, "heap_bytes": heap, "max_frames": max(1, min(MAX_FRAMES, free // input_bytes))}
