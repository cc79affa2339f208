"""L3 (HyperRAM) transfer ESTIMATE: what the L3 step's copies cost and how much of it compute hides.

One L3 <-> L2 copy of n bytes costs target l3.transfer_setup_cycles + n / l3.l3_l2_bytes_per_cycle
cluster cycles (ASSUMPTIONS, see the notes of targets/gap8.json). The HyperBus is one resource:
copies run one after another in issue order (FIFO), each starting when it is issued or when the
previous one ends, whichever is later; compute runs meanwhile. The frame is walked layer by layer
on one clock (cluster cycles from the start of the frame):
- Streamed params (params_home "l3"): the copy is issued right before layer params_issue_before
  runs and waited for right before its own layer; the wait (done - now, if positive) is the
  layer's exposed time; hidden = no wait.
- Row groups (an activation tensor in L3): the layer's group loads and stores
  (planner/l3.py::group_traffic) go on the bus when the layer starts; the first load and the last
  store cannot overlap the layer's compute, the rest can: exposed = wait for the bus + first load
  + last store + max(0, the remaining copies - the layer's compute).
Exposed cycles are added to the layer's est["cycles"] and so to the frame's. Not modelled: the
L3 copies' contention with the cluster DMA for L2 bandwidth, the FC's uDMA programming jitter,
HyperRAM refresh; a copy issued before layer 0 does not overlap the previous frame.
"""
from __future__ import annotations

from d2d_deploy.planner import cost
from d2d_deploy.planner.types import LayerPlan


def copy_cycles(n_bytes: int, target: dict, transfers: int = 1) -> float:
    """Cycles of `transfers` L3 <-> L2 copies moving n_bytes in all (ESTIMATE)."""
    l3 = target["l3"]
    return transfers * l3["transfer_setup_cycles"] + n_bytes / l3["l3_l2_bytes_per_cycle"]


def timeline(cycles: list[float], streamed: dict[int, tuple[int, int]], traffic: dict[int, list[int]],
             target: dict) -> list[tuple[int, float, float]]:
    """(L3 bytes, L3 copy cycles, exposed cycles) of every layer (see the module docstring).

    cycles: each layer's estimate without L3; streamed: layer index -> (params bytes, index of
    the layer before which its copy is issued); traffic: layer index -> its row-group copies'
    bytes, in order."""
    issued: dict[int, list[int]] = {}
    for k, (_, issue) in sorted(streamed.items()):
        issued.setdefault(issue, []).append(k)
    now = bus_free = 0.0
    done: dict[int, float] = {}
    out = []
    for j, compute in enumerate(cycles):
        for k in issued.get(j, []):
            bus_free = max(now, bus_free) + copy_cycles(streamed[k][0], target)
            done[k] = bus_free
        l3_bytes, l3_cycles, exposed = 0, 0.0, 0.0
        if j in streamed:
            l3_bytes += streamed[j][0]
            l3_cycles += copy_cycles(streamed[j][0], target)
            exposed += max(0.0, done[j] - now)
        copies = traffic.get(j, [])
        if copies:
            start = max(now + exposed, bus_free)
            group_cycles = [copy_cycles(n, target) for n in copies]
            edges = group_cycles[0] + (group_cycles[-1] if len(copies) > 1 else 0.0)
            exposed += (start - now - exposed) + edges + max(0.0, sum(group_cycles) - edges - compute)
            bus_free = start + sum(group_cycles)
            l3_bytes += sum(copies)
            l3_cycles += sum(group_cycles)
        out.append((l3_bytes, l3_cycles, exposed))
        now += compute + exposed
    return out


def apply_l3_costs(layers: list[LayerPlan], traffic: dict[int, list[int]], target: dict, macs: list[int]) -> None:
    """Fill each L3-using layer's l3_est and add its exposed cycles to est["cycles"] (in place)."""
    streamed = {k: (lp.params_bytes, lp.params_issue_before) for k, lp in enumerate(layers) if lp.params_home == "l3"}
    for j, (lp, (l3_bytes, l3_cycles, exposed)) in enumerate(
            zip(layers, timeline([lp.est["cycles"] for lp in layers], streamed, traffic, target))):
        if not l3_bytes:
            continue
        exposed_cycles = int(round(exposed))
        lp.l3_est = {"label": cost.LABEL, "l3_bytes": l3_bytes, "l3_cycles": int(round(l3_cycles)),
                     "hidden": exposed_cycles == 0, "exposed_cycles": exposed_cycles}
        cycles = lp.est["cycles"] + exposed_cycles
        lp.est = {**lp.est, "cycles": cycles, "mac_per_cycle": macs[j] / cycles,
                  "peak_pct": 100.0 * macs[j] / cycles / cost.peak_macs_per_cycle(target)}
