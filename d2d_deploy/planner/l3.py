"""L3 placement: what moves to the HyperRAM when the static L2 plan does not fit (issue 12).

Called by plan.py only when the L2 plan without L3 is over the target's L2 (rule zero: a network
that fits keeps exactly its plan). The plan fields are documented in planner/types.py.
1. Streamed params. Layers' packed params (l2.weight_arrays, each padded to 4 B) move to L3.
   The streamed layers share two L2 stream slots (l3_stream.0/.1, whole-frame arena buffers,
   each as large as its largest user); a layer's copy is issued right after the previous user of
   its slot has run (before layer 0 for a slot's first user), so it overlaps the compute of every
   layer in between; no layer in that window reads the slot and one slot's copies never overlap.
   Which layers and which slots: among the sets "the n largest" (n = 1, 2, ...) and every slot
   assignment of each (up to MAX_SLOT_SEARCH layers; beyond, alternating), the one that fits L2
   with the fewest exposed copy cycles (l3_cost.timeline), then the least L3 traffic, then the
   smallest slots. Streaming only the largest layer saves nothing (its slot is as big as its
   arrays): the saving is the streamed params minus the slots.
2. Activation spill, only if every layer with params is streamed (in the assignment with the
   smallest slots) and L2 still does not fit:
   activation tensors (not the camera frames, not network outputs), largest first, move to L3
   until it fits. Every layer that writes or reads one is re-tiled in "hwc" order (H outermost),
   with tiles of at most 32, 16, ..., 1 output rows (the tallest that lets L2 fit, else the one
   that needs least L2), so its tiles form row groups: one group per tile row of the output, its input rows the union
   of the group's input tiles (halo rows included; overlapping rows are loaded again). Each
   spilled tensor gets two stage buffers (stage.<T>.0/.1) of the largest row range any group
   moves, live from its first to its last user. A tensor whose stages would not be smaller than
   the tensor itself is not spilled.
3. The L3 plan: the params image (streamed layers in layer order), then the spilled tensors, all
   4-byte aligned; over the target's l3.hyperram_bytes is a BudgetError, and so is an L2 plan that
   still does not fit with everything streamed and spilled (naming the peak layer and the largest
   params).
Then l3_cost.py adds the copies' exposed cycles to the estimate.
"""
from __future__ import annotations

from d2d_deploy.errors import BudgetError
from d2d_deploy.ir import IntGraph, layer_macs
from d2d_deploy.planner.l2 import L2Plan, _align, lifetimes, over_budget_message, plan_l2, weight_arrays
from d2d_deploy.planner.l3_cost import apply_l3_costs, timeline
from d2d_deploy.planner.types import L2Buffer, L3Buffer, LayerPlan

PARAM_ALIGN = 4  # every params array padded to 4 B (L3_CONTRACT.md)
N_SLOTS = 2
MAX_SLOT_SEARCH = 10  # streamed layers up to which every slot assignment is tried (2^(n-1) of them)
ROW_CAPS = (None, 32, 16, 8, 4, 2, 1)  # output rows per tile (= per row group) tried for a spilled tensor's users


def packed_params_bytes(graph: IntGraph, layer) -> int:
    """Bytes of a layer's params packed for one copy: its arrays in order, each padded to 4 B."""
    return sum(_align(size, PARAM_ALIGN) for _, size in weight_arrays(graph, layer))


def stream_schedule(streamed: list[int], slots: dict[int, int] | None = None) -> dict[int, tuple[int, int]]:
    """Layer index -> (stream slot, index of the layer before which its copy is issued): the copy
    is issued right after the previous user of the same slot has run (before layer 0 for a slot's
    first user). slots: layer index -> slot (default: alternating in execution order)."""
    order = sorted(streamed)
    slots = slots or {k: i % N_SLOTS for i, k in enumerate(order)}
    last: dict[int, int] = {}
    schedule = {}
    for k in order:
        schedule[k] = (slots[k], last[slots[k]] + 1 if slots[k] in last else 0)
        last[slots[k]] = k
    return schedule


def slot_assignments(streamed: list[int]):
    """Every slot map of the streamed layers (the first in slot 0: the slots are interchangeable);
    beyond MAX_SLOT_SEARCH layers only the alternating one."""
    order = sorted(streamed)
    if len(order) > MAX_SLOT_SEARCH:
        yield {k: i % N_SLOTS for i, k in enumerate(order)}
        return
    for bits in range(2 ** max(0, len(order) - 1)):
        yield {k: 0 if i == 0 else (bits >> (i - 1)) & 1 for i, k in enumerate(order)}


def row_groups(lp: LayerPlan) -> list[dict]:
    """One group per output tile row, in execution order; requires H-outermost ("hwc") tiles."""
    groups: list[dict] = []
    for t, tile in enumerate(lp.tiles):
        if groups and tuple(groups[-1]["out_h"]) == tile.out_h:
            g = groups[-1]
            g["in_h"] = [min(g["in_h"][0], tile.in_h[0]), max(g["in_h"][1], tile.in_h[1])]
            g["tiles"][1] = t + 1
        else:
            if any(tuple(g["out_h"]) == tile.out_h for g in groups):
                raise AssertionError(f"layer '{lp.name}': tiles of output rows {tile.out_h} are not contiguous")
            groups.append({"out_h": list(tile.out_h), "in_h": list(tile.in_h), "tiles": [t, t + 1]})
    return groups


def _row_bytes(graph: IntGraph, tensor: str) -> int:
    info = graph.tensor(tensor)
    return info.nbytes // info.shape[0]


def group_traffic(graph: IntGraph, layer, groups: list[dict], spilled: set[str]) -> list[int]:
    """Bytes of each L3 copy of a layer's row groups, in order: per group its L3-resident inputs'
    rows [a, b), then its output rows [r0, r1) if the output is L3-resident."""
    copies = []
    for g in groups:
        copies += [(g["in_h"][1] - g["in_h"][0]) * _row_bytes(graph, name) for name in layer.inputs if name in spilled]
        if layer.output in spilled:
            copies.append((g["out_h"][1] - g["out_h"][0]) * _row_bytes(graph, layer.output))
    return copies


def _users(graph: IntGraph, tensor: str) -> list[int]:
    return [i for i, layer in enumerate(graph.layers) if layer.output == tensor or tensor in layer.inputs]


def _stage_bytes(graph: IntGraph, tensor: str, layers: list[LayerPlan]) -> int:
    """Bytes of one stage buffer of a spilled tensor: the largest row range any group moves."""
    rows = 0
    for i in _users(graph, tensor):
        layer = graph.layers[i]
        for g in row_groups(layers[i]):
            if layer.output == tensor:
                rows = max(rows, g["out_h"][1] - g["out_h"][0])
            if tensor in layer.inputs:
                rows = max(rows, g["in_h"][1] - g["in_h"][0])
    return rows * _row_bytes(graph, tensor)


class _Placement:
    """The L3 decisions so far and the L2 plan they give."""

    def __init__(self, graph: IntGraph, target: dict, layers: list[LayerPlan]):
        self.graph, self.target, self.layers = graph, target, layers
        self.params = [packed_params_bytes(graph, layer) for layer in graph.layers]
        self.streamed: list[int] = []
        self.slots: dict[int, int] | None = None  # None: alternating
        self.spilled: list[str] = []

    def slot_bytes(self, slots=None) -> list[int]:
        sizes = [0] * N_SLOTS
        for k, (slot, _) in stream_schedule(self.streamed, slots or self.slots).items():
            sizes[slot] = max(sizes[slot], self.params[k])
        return sizes

    def traffic(self) -> dict[int, list[int]]:
        spilled = set(self.spilled)
        return {i: group_traffic(self.graph, layer, row_groups(self.layers[i]), spilled)
                for i, layer in enumerate(self.graph.layers) if layer.output in spilled or spilled.intersection(layer.inputs)}

    def exposed(self, slots, traffic) -> float:
        schedule = stream_schedule(self.streamed, slots)
        streamed = {k: (self.params[k], issue) for k, (_, issue) in schedule.items()}
        cycles = [lp.est["cycles"] for lp in self.layers]  # without L3 (l3_cost adds it at the end)
        return sum(e for _, _, e in timeline(cycles, streamed, traffic, self.target))

    def choose_slots(self, prefixes: list[list[int]]) -> L2Plan | None:
        """Among the streamed sets `prefixes` and all their slot assignments, the one that fits L2
        with the fewest exposed copy cycles (then the least L3 traffic, then the smallest slots);
        sets self.streamed/self.slots and returns its L2 plan, or None (and leaves them) if none fits."""
        before = self.streamed, self.slots
        traffic = self.traffic()
        ranked = []
        for streamed in prefixes:
            self.streamed = streamed
            for slots in slot_assignments(streamed):
                ranked.append((self.exposed(slots, traffic), sum(self.params[k] for k in streamed),
                               sum(self.slot_bytes(slots)), len(ranked), streamed, slots))
        ranked.sort(key=lambda r: r[:4])
        for *_, streamed, slots in ranked:
            self.streamed, self.slots = streamed, slots
            l2 = self.l2()
            if l2.used <= l2.capacity:
                return l2
        self.streamed, self.slots = before
        return None

    def extra_buffers(self) -> list[L2Buffer]:
        n = len(self.graph.layers)
        slots = self.slot_bytes()
        extra = [L2Buffer(f"l3_stream.{s}", "l3_stream", 0, size, -1, n - 1) for s, size in enumerate(slots) if size]
        for tensor in self.spilled:
            users = _users(self.graph, tensor)
            size = _stage_bytes(self.graph, tensor, self.layers)
            extra += [L2Buffer(f"stage.{tensor}.{s}", "l3_stage", 0, size, min(users), max(users)) for s in range(2)]
        return extra

    def l2(self) -> L2Plan:
        names = frozenset(self.graph.layers[k].name for k in self.streamed)
        return plan_l2(self.graph, self.target, self.layers, names, frozenset(self.spilled), tuple(self.extra_buffers()),
                       check=False)


def _spill_candidates(graph: IntGraph) -> list[str]:
    outputs = set(graph.outputs)
    spans = lifetimes(graph)
    names = [name for name in spans if name not in outputs]
    return sorted(names, key=lambda name: (-graph.tensor(name).nbytes, spans[name][0]))


def place_l3(graph: IntGraph, target: dict, layers: list[LayerPlan], replan_hwc) -> tuple[list[LayerPlan], L2Plan, list[L3Buffer]]:
    """Stream params, then spill activations, until the L2 plan fits (see the module docstring).

    replan_hwc(layer, max_rows) -> LayerPlan: the layer's best tiling in "hwc" order with tiles of
    at most max_rows output rows (None: any), for row groups.
    Returns the layer plans (with the L3 fields filled and the L3 cost applied), the L2 plan and
    the L3 buffers."""
    place = _Placement(graph, target, list(layers))
    capacity = target["l2"]["total_bytes"]
    largest_first = sorted((k for k, b in enumerate(place.params) if b), key=lambda k: (-place.params[k], k))
    l2 = place.choose_slots([largest_first[:n] for n in range(1, len(largest_first) + 1)])
    if l2 is None:  # every layer streamed, in the assignment with the smallest slots, then spill
        place.streamed = largest_first
        place.slots = min(slot_assignments(largest_first), key=lambda slots: sum(place.slot_bytes(slots)))
        l2 = place.l2()
    if l2.used > capacity:
        for tensor in _spill_candidates(graph):
            best = None
            for rows in ROW_CAPS:  # tallest row groups first (fewer copies); keep the first that fits
                trial = list(place.layers)
                try:
                    for i in _users(graph, tensor):
                        trial[i] = replan_hwc(graph.layers[i], rows)
                except BudgetError:  # no tiling that short fits L1
                    continue
                if 2 * _stage_bytes(graph, tensor, trial) >= graph.tensor(tensor).nbytes:
                    continue
                layers_before = place.layers
                place.layers, place.spilled = trial, place.spilled + [tensor]
                used = place.l2().used
                place.layers, place.spilled = layers_before, place.spilled[:-1]
                if best is None or used < best[0]:
                    best = (used, trial)
                if used <= capacity:
                    break
            if best is None:
                continue
            place.layers = best[1]
            place.spilled.append(tensor)
            l2 = place.l2()
            if l2.used <= capacity:
                l2 = place.choose_slots([place.streamed]) or l2  # the best-hidden assignment that still fits
                break
    if l2.used > capacity:
        biggest = max(range(len(place.params)), key=place.params.__getitem__)
        raise BudgetError(
            f"{over_budget_message(l2, 'arena incl. L3 stream slots and stage buffers')}, with the params of "
            f"{len(place.streamed)} layers streamed from L3 (largest: layer '{graph.layers[biggest].name}', "
            f"{place.params[biggest]:,} B in one stream slot) and {len(place.spilled)} activation tensors in L3")
    out, l3_buffers, offset = [], [], 0
    schedule = stream_schedule(place.streamed, place.slots)
    spilled = set(place.spilled)
    traffic: dict[int, list[int]] = {}
    for i, (layer, lp) in enumerate(zip(graph.layers, place.layers)):
        fields = {"params_bytes": place.params[i]}
        if i in schedule:
            slot, issue = schedule[i]
            fields.update(params_home="l3", params_l3_offset=offset, params_slot=slot, params_issue_before=issue)
            l3_buffers.append(L3Buffer(f"{layer.name}.params", "params", offset, place.params[i]))
            offset += place.params[i]
        if layer.output in spilled or spilled.intersection(layer.inputs):
            fields["row_groups"] = row_groups(lp)
            traffic[i] = group_traffic(graph, layer, fields["row_groups"], spilled)
        out.append(LayerPlan(**{**lp.__dict__, **fields}))
    for tensor in place.spilled:
        l3_buffers.append(L3Buffer(tensor, "activation", offset, graph.tensor(tensor).nbytes))
        offset = _align(offset + graph.tensor(tensor).nbytes, PARAM_ALIGN)
    hyperram = target["l3"]["hyperram_bytes"]
    if offset > hyperram:
        raise BudgetError(f"network needs {offset:,} B of L3 (params image "
                          f"{sum(b.size for b in l3_buffers if b.kind == 'params'):,} B + spilled activations); "
                          f"HyperRAM capacity {hyperram:,} B, {offset - hyperram:,} B over")
    apply_l3_costs(out, traffic, target, [layer_macs(graph, layer) for layer in graph.layers])
    return out, l2, l3_buffers
