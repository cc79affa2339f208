"""The planner driver: `plan_network(graph, target) -> NetworkPlan`, and plan.json I/O.

Per layer, every candidate tile shape (tiler.search_axes: sizes giving distinct tile counts,
multiples of 8/2/4, full sizes) in both loop orders is sized with the L1 formula (l1.py) and
costed with the GAP8 estimate (cost.py), all at once as numpy arrays; the fastest tiling that
fits the L1 tile budget wins (ties: fewer tiles, then sizes aligned to 8/2/4, then less L1). Then the static L2 plan (l2.py);
only if it does not fit, the L3 step (l3.py: params streamed from HyperRAM, then activations
spilled along H) and its cost (l3_cost.py).
"""
from __future__ import annotations

import json
from dataclasses import fields
from pathlib import Path

import numpy as np

from d2d_deploy.atomic import write_text_atomic
from d2d_deploy.errors import BudgetError, D2DError
from d2d_deploy.ir import IntGraph, Layer, layer_macs
from d2d_deploy.planner import cost
from d2d_deploy.planner.l1 import buffer_count, l1_terms, l1_usage, scratch
from d2d_deploy.planner.l2 import over_budget_message, plan_l2
from d2d_deploy.planner.l3 import packed_params_bytes, place_l3
from d2d_deploy.planner.tiler import AXIS_MULTIPLE, ORDERS, AxisOptions, layer_geometry, make_tiles, search_axes, traffic
from d2d_deploy.planner.types import L1Usage, L2Buffer, L3Buffer, LayerPlan, NetworkPlan, Tile

PLAN_FORMAT = "d2d_deploy.plan"
PLAN_VERSION = 1


class PlanFormatError(D2DError):
    """A plan.json is missing, corrupted, or not a plan written by d2d_deploy (exit 2)."""


def _kib(n) -> str:
    return f"{n / 1024:.1f}"


def _on_axis(ax: AxisOptions, axis: int) -> AxisOptions:
    shape = [1, 1, 1]
    shape[axis] = -1
    return AxisOptions(*(getattr(ax, f.name).reshape(shape) for f in fields(AxisOptions)))


def _too_big(layer: Layer, sizes: tuple, terms: dict, buffers, scratch_c, l1_total, budget: int) -> BudgetError:
    """The error for a layer whose smallest tile misses the budget: what that tile needs, by term."""
    i = np.unravel_index(np.argmin(l1_total), l1_total.shape)
    t = {k: v[i] for k, v in terms.items()}
    shape = "x".join(str(s.ravel()[i[axis]]) for axis, s in enumerate(sizes))
    times = " x2 for double buffering," if buffers[i] == 2 else ""
    err = BudgetError(
        f"layer '{layer.name}' needs >= {_kib(l1_total[i])} KiB ({int(l1_total[i]):,} B) of L1 with its smallest tile "
        f"{shape} (input {_kib(t['in_bytes'])} + output {_kib(t['out_bytes'])} + weights {_kib(t['weight_bytes'])} + "
        f"kappa/lambda {_kib(t['kappa_lambda_bytes'])} KiB,{times} + scratch {_kib(scratch_c[i])} KiB); "
        f"budget {_kib(budget)} KiB ({budget:,} B)")
    err.l1_needed = int(l1_total[i])
    return err


def plan_layer(graph: IntGraph, layer: Layer, target: dict, orders: tuple[str, ...] = ORDERS,
               max_rows: int | None = None) -> LayerPlan:
    """The fastest tiling of one layer that fits the target's L1 tile budget (loop orders `orders`;
    tiles of at most `max_rows` output rows if given: the L3 step's row groups)."""
    geom = layer_geometry(graph, layer)
    h, w, c = (_on_axis(ax, axis) for axis, ax in enumerate(search_axes(geom)))
    grid = np.broadcast_shapes(h.size.shape, w.size.shape, c.size.shape)

    def full(a):  # every quantity as an array over the (H, W, C) candidate grid
        return np.broadcast_to(a, grid)

    cores, double_buffer = target["cores"], target["double_buffer"]
    budget = target["l1"]["tile_budget_bytes"]
    terms = {k: full(v) for k, v in l1_terms(geom, h.in_max, w.in_max, h.size, w.size, c.size).items()}
    n_tiles = full(h.n_tiles * w.n_tiles * c.n_tiles)
    buffers = full(buffer_count(n_tiles, double_buffer))
    scratch_c = full(scratch(geom, cores))
    l1_total = buffers * sum(terms.values()) + scratch_c
    fits = l1_total <= budget
    if max_rows is not None:
        fits = fits & (full(h.size) <= max_rows)
    if not fits.any():
        raise _too_big(layer, (h.size, w.size, c.size), terms, buffers, scratch_c, l1_total, budget)
    model_compute = full(cost.compute_total(geom, h, w, c, cores))
    fit = cost.calibration(geom, target)
    compute = cost.calibrated_compute(model_compute, n_tiles, fit)
    # kernel policy as a tie-break: H_out % 8, even W_out, C_out % 4 (or the full axis)
    misaligned = full(sum((ax.size % m != 0) & (ax.size != n) for ax, m, n in zip((h, w, c), AXIS_MULTIPLE, geom.out_shape)))
    best = None
    for order in orders:
        moved = {k: full(v) for k, v in traffic(geom, h, w, c, order).items()}
        dma = full(cost.dma_cycles(moved, target)) * fit["dma_scale"]
        cycles = np.where(fits, cost.layer_cycles(compute, dma, n_tiles, double_buffer, fit["per_layer_cycles"]), np.inf)
        # lexsort: the last key is primary -> fastest, then fewest tiles, then aligned, then least L1
        keys = [a.ravel() for a in (l1_total, misaligned, n_tiles, cycles)]
        i = np.unravel_index(np.lexsort(keys)[0], grid)
        if best is None or cycles[i] < best[0]:
            best = (cycles[i], order, i, moved["bytes"][i], dma[i])
    cycles, order, i, dma_bytes, dma = best
    tile_shape = tuple(int(ax.size.ravel()[i[axis]]) for axis, ax in enumerate((h, w, c)))
    l1 = l1_usage(graph, layer, tile_shape, target)
    if l1.total != l1_total[i]:  # the search and the formula codegen uses must agree
        raise AssertionError(f"layer '{layer.name}': search sized {l1_total[i]} B of L1, l1_usage {l1.total} B")
    macs = layer_macs(graph, layer)
    cycles = int(round(float(cycles)))
    est = {"label": cost.LABEL, "cycles": cycles, "compute_cycles": int(round(float(compute[i]))),
           "model_compute_cycles": int(round(float(model_compute[i]))),
           "dma_cycles": int(round(float(dma))), "mac_per_cycle": macs / cycles,
           "peak_pct": 100.0 * macs / cycles / cost.peak_macs_per_cycle(target)}
    return LayerPlan(layer.name, layer.op, tile_shape, make_tiles(geom, tile_shape, order), l1, int(dma_bytes), est,
                     order)


def plan_network(graph: IntGraph, target: dict, use_l3: bool = True) -> NetworkPlan:
    """Tile every layer and place L2 (and L3 if L2 does not fit and `use_l3`); BudgetError if a
    layer misses L1 (naming the budget the whole network needs, so one retry suffices) or the
    network misses L2 (even with L3)."""
    layers, short = [], []
    for layer in graph.layers:
        try:
            layers.append(plan_layer(graph, layer, target))
        except BudgetError as exc:
            if not hasattr(exc, "l1_needed"):
                raise
            short.append(exc)
    if short:
        worst = max(short, key=lambda e: e.l1_needed)
        err = BudgetError(f"L1 tile budget {target['l1']['tile_budget_bytes']:,} B is too small for {len(short)} of "
                          f"{len(graph.layers)} layers; the whole network needs >= {worst.l1_needed:,} B (--l1 "
                          f"{worst.l1_needed}): {worst}")
        err.l1_needed = worst.l1_needed
        raise err
    for layer, lp in zip(graph.layers, layers):
        lp.params_bytes = packed_params_bytes(graph, layer)
    l3_keys = ("hyperram_bytes", "l3_l2_bytes_per_cycle", "transfer_setup_cycles")
    l2 = plan_l2(graph, target, layers, check=not use_l3)
    l3_buffers: list[L3Buffer] = []
    if l2.used > l2.capacity:
        missing = [k for k in l3_keys if k not in target.get("l3", {})]
        if missing:
            raise BudgetError(f"{over_budget_message(l2)}; target '{target['name']}' has no L3 to stream from "
                              f"(field 'l3.{missing[0]}' missing)")
        layers, l2, l3_buffers = place_l3(graph, target, layers, lambda layer, rows: plan_layer(graph, layer, target, ("hwc",), rows))
    cycles = sum(lp.est["cycles"] for lp in layers)
    macs = sum(layer_macs(graph, layer) for layer in graph.layers)
    fps = {name: op["cluster_mhz"] * 1e6 / cycles for name, op in target["op_points"].items()}
    est = {"label": cost.LABEL, "cycles_per_frame": cycles, "total_macs": macs, "mac_per_cycle": macs / cycles,
           "peak_pct": 100.0 * macs / cycles / cost.peak_macs_per_cycle(target),
           "fps": fps[target["op_point"]], "fps_by_op_point": fps}
    return NetworkPlan(target, layers, l2.buffers, l2.capacity, l2.used, l2.lower_bound, est, graph.name,
                       l2.code_reserve, l2.weights_bytes, l2.arena_bytes, l2.peak_layer, l2.tables_bytes, l3_buffers,
                       target["l3"]["hyperram_bytes"] if l3_buffers else 0,
                       max((b.offset + b.size for b in l3_buffers), default=0),
                       sum(b.size for b in l3_buffers if b.kind == "params"))


def save_plan(plan: NetworkPlan, path: str | Path) -> None:
    """Write plan.json atomically (temp file + rename)."""
    write_text_atomic(path, json.dumps({"format": PLAN_FORMAT, "version": PLAN_VERSION, **plan.to_dict()}, indent=1) + "\n")


def _tuples(d: dict, keys) -> dict:
    return {k: (tuple(v) if k in keys else v) for k, v in d.items()}


def load_plan(path: str | Path) -> NetworkPlan:
    """Read a plan.json written by save_plan back into a NetworkPlan (errors name the file)."""
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise PlanFormatError(f"plan '{path}': no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise PlanFormatError(f"plan '{path}': not readable JSON ({type(exc).__name__})") from None
    if not isinstance(data, dict) or data.get("format") != PLAN_FORMAT:
        raise PlanFormatError(f"plan '{path}': not a d2d_deploy plan (field 'format' is not '{PLAN_FORMAT}')")
    if data.get("version") != PLAN_VERSION:
        raise PlanFormatError(f"plan '{path}': version {data.get('version')!r}, this d2d-deploy reads {PLAN_VERSION}")
    try:
        layers = [LayerPlan(**{**lp, "tile_shape": tuple(lp["tile_shape"]), "l1": L1Usage(**lp["l1"]),
                               "tiles": [Tile(**_tuples(t, ("out_h", "out_w", "out_c", "in_h", "in_w", "in_c", "pad")))
                                         for t in lp["tiles"]]})
                  for lp in data["layers"]]
        body = {k: v for k, v in data.items() if k not in ("format", "version", "layers", "l2_buffers", "l3_buffers")}
        return NetworkPlan(layers=layers, l2_buffers=[L2Buffer(**b) for b in data["l2_buffers"]],
                           l3_buffers=[L3Buffer(**b) for b in data.get("l3_buffers", [])], **body)
    except (KeyError, TypeError) as exc:
        raise PlanFormatError(f"plan '{path}': malformed ({type(exc).__name__}: {exc})") from None
