"""The deployment report: data first (`build_report` -> JSON-able dict), then renderings:
text (an embedded-compiler style summary + per-layer table), Markdown, CSV and PNG plots
(L2 plan over layer-time, estimated cycles per layer). Cycle and fps figures are ESTIMATES.
A plan that uses L3 (planner/l3.py) adds the "l3" section (used/capacity, image, traffic per
frame) and per layer the params home, L3 bytes/cycles and whether the copy hides behind compute;
text and Markdown show the L3 columns only then (the CSV always has them).
"""
from __future__ import annotations

import csv
import io
from pathlib import Path

from d2d_deploy.atomic import write_bytes_atomic
from d2d_deploy.ir import IntGraph, layer_macs
from d2d_deploy.planner import cost
from d2d_deploy.planner.l2 import weight_arrays
from d2d_deploy.planner.types import NetworkPlan

REPORT_FORMAT = "d2d_deploy.report"
UNITS = {"total_macs": "MAC", "weights_bytes": "B", "l1.*": "B", "l2.*": "B", "l2.overhead_pct": "%",
         "est.cycles_per_frame": "cluster cycles", "est.fps": "frames/s", "est.mac_per_cycle": "MAC/cycle",
         "layers[].macs": "MAC", "layers[].*_bytes": "B", "layers[].est_cycles": "cluster cycles",
         "l3.*_bytes": "B", "l3.*_cycles": "cluster cycles", "layers[].l3_*cycles": "cluster cycles"}
COLUMNS = [  # (key, header, format)
    ("name", "layer", "{}"), ("op", "op", "{}"), ("in_shape", "in HxWxC", "{}"), ("out_shape", "out HxWxC", "{}"),
    ("macs", "MAC", "{:,}"), ("weights_bytes", "weights B", "{:,}"), ("tile", "tile HxWxC", "{}"),
    ("n_tiles", "tiles", "{:,}"), ("l1_bytes", "L1 B", "{:,}"), ("dma_bytes", "DMA B", "{:,}"),
    ("est_cycles", "est. cycles", "{:,}"), ("est_mac_per_cycle", "MAC/cycle", "{:.2f}"),
]
L3_COLUMNS = [("params_home", "params", "{}"), ("l3_bytes", "L3 B", "{:,}"), ("l3_cycles", "L3 cycles", "{:,}"),
              ("l3_status", "L3 copy", "{}")]


L2_PARTS = (("activation_arena", "activation arena"), ("weights", "int8 weights"), ("kappa_lambda", "kappa/lambda"),
            ("luts", "LUTs"), ("tile_tables", "tile tables"), ("code_and_runtime", "code and runtime"))


def _hwc(shape) -> str:
    return "x".join(str(s) for s in shape)


def is_paper_fcnn(graph: IntGraph) -> bool:
    """The paper's measurement is a fair reference only for the FCNN."""
    return graph.meta.get("arch") == "fcnn" or graph.name.lower() == "fcnn"


def l2_breakdown(plan: NetworkPlan, weights_by_kind: dict[str, int], image: dict | None) -> dict:
    """What the program puts in L2, by part (B). The code, runtime data, stacks and libraries are
    the target's reserve (ESTIMATE) or, with a measured program image (codegen/program_image.py),
    the image's bytes that are not weights or tile tables."""
    consts = weights_by_kind.get("weight", 0) + weights_by_kind.get("kappa_lambda", 0) + weights_by_kind.get("lut", 0)
    parts = {"activation_arena": plan.l2_arena_bytes, "weights": weights_by_kind.get("weight", 0),
             "kappa_lambda": weights_by_kind.get("kappa_lambda", 0), "luts": weights_by_kind.get("lut", 0),
             "tile_tables": plan.l2_tables_bytes}
    if image is None:
        code = plan.l2_code_reserve + plan.l2_weights_bytes - consts  # alignment padding of the arrays goes with it
        how = "ESTIMATE: the target's l2.code_reserve_bytes (code, runtime data, stacks, libraries)"
    else:
        code = image["total"] - consts - plan.l2_tables_bytes
        how = f"measured: {image['backend']} ELF {image['elf']} ({image['total']:,} B of L2 sections) minus the arrays above"
    parts["code_and_runtime"] = code
    return {"parts": parts, "code_and_runtime_source": how, "measured": image is not None,
            "used": sum(parts.values()), "image": image}


def build_report(graph: IntGraph, plan: NetworkPlan, source: str | None = None, image: dict | None = None) -> dict:
    """Everything the renderings show, as plain JSON-able data (bytes in B, cycles in cluster cycles).
    `image`: the measured program image of a build (codegen/program_image.measure), else the
    code is the target's reserve (ESTIMATE)."""
    target = plan.target
    op = target["op_points"][target["op_point"]]
    weights_by_layer: dict[str, int] = {}
    weights_by_kind: dict[str, int] = {}
    for buf in plan.l2_buffers:
        if buf.kind == "weights":
            layer_name, array = buf.name.rsplit(".", 1)
            weights_by_layer[layer_name] = weights_by_layer.get(layer_name, 0) + buf.size
            kind = {"kappa2": "kappa_lambda", "kappa": "kappa_lambda", "lambda": "kappa_lambda"}.get(array, array)
            weights_by_kind[kind] = weights_by_kind.get(kind, 0) + buf.size
    layers = []
    for layer, lp in zip(graph.layers, plan.layers):
        layers.append({
            "name": lp.name, "op": lp.op, "in_shape": _hwc(graph.in_shape(layer)), "out_shape": _hwc(graph.out_shape(layer)),
            "macs": layer_macs(graph, layer), "weights_bytes": weights_by_layer.get(lp.name, 0),
            "tile": list(lp.tile_shape), "n_tiles": len(lp.tiles), "order": lp.order, "l1_bytes": lp.l1.total,
            "l1": {"in_bytes": lp.l1.in_bytes, "out_bytes": lp.l1.out_bytes, "weight_bytes": lp.l1.weight_bytes,
                   "kappa_lambda_bytes": lp.l1.kappa_lambda_bytes, "scratch_bytes": lp.l1.scratch_bytes,
                   "buffers": lp.l1.buffers},
            "dma_bytes": lp.dma_bytes, "est_cycles": lp.est["cycles"], "est_compute_cycles": lp.est["compute_cycles"],
            "est_dma_cycles": lp.est["dma_cycles"], "est_mac_per_cycle": lp.est["mac_per_cycle"],
            "est_peak_pct": lp.est["peak_pct"], "params_home": lp.params_home, "params_bytes": lp.params_bytes,
            "l3_bytes": lp.l3_est.get("l3_bytes", 0), "l3_cycles": lp.l3_est.get("l3_cycles", 0),
            "l3_exposed_cycles": lp.l3_est.get("exposed_cycles", 0), "l3_hidden": lp.l3_est.get("hidden", True),
            "l3_status": _l3_status(lp), "row_groups": len(lp.row_groups),
        })
        if lp.params_home == "l3":  # its arrays are not L2 buffers
            layers[-1]["weights_bytes"] = sum(size for _, size in weight_arrays(graph, layer))
    l1_peak = max(plan.layers, key=lambda lp: lp.l1.total)
    l2 = l2_breakdown(plan, weights_by_kind, image)
    lower_bound = plan.l2_lower_bound + l2["used"] - plan.l2_used  # the same non-arena part as `used`
    est = plan.est
    reference = None
    if is_paper_fcnn(graph):
        ref = cost.PAPER_REFERENCE
        reference = {**ref, "ratio_paper_over_estimate": ref["cycles_per_frame"] / est["cycles_per_frame"]}
    return {
        "format": REPORT_FORMAT, "graph": graph.name, "source": source, "label": cost.LABEL,
        "target": {"name": target["name"], "source": target["source"], "cores": target["cores"],
                   "double_buffer": target["double_buffer"], "op_point": target["op_point"],
                   "fc_mhz": op["fc_mhz"], "cluster_mhz": op["cluster_mhz"], "vdd_v": op["vdd_v"],
                   "op_points": target["op_points"], "overrides": target["overrides"]},
        "total_macs": est["total_macs"],
        "weights_bytes": plan.l2_weights_bytes, "weights": weights_by_kind,
        "l1": {"capacity": target["l1"]["tile_budget_bytes"], "total": target["l1"]["total_bytes"],
               "stacks": target["l1"]["stacks_bytes"], "used": l1_peak.l1.total, "peak_layer": l1_peak.name},
        "l2": {"capacity": plan.l2_capacity, "used": l2["used"], "lower_bound": lower_bound,
               "overhead_pct": 100.0 * (l2["used"] - lower_bound) / lower_bound,
               "code_reserve": plan.l2_code_reserve, "weights": plan.l2_weights_bytes, "arena": plan.l2_arena_bytes,
               "tile_tables": plan.l2_tables_bytes, "peak_layer": plan.l2_peak_layer, "breakdown": l2["parts"],
               "code_and_runtime_source": l2["code_and_runtime_source"], "measured": l2["measured"],
               "image": l2["image"]},
        "est": {"label": cost.LABEL, "cycles_per_frame": est["cycles_per_frame"], "fps": est["fps"],
                "fps_by_op_point": est["fps_by_op_point"], "mac_per_cycle": est["mac_per_cycle"],
                "peak_mac_per_cycle": cost.peak_macs_per_cycle(target), "peak_pct": est["peak_pct"],
                "reference": reference},
        "l3": _l3_section(plan),
        "layers": layers,
        "units": UNITS,
    }


def _l3_status(lp) -> str:
    if not lp.l3_est:
        return "-"
    return "hidden" if lp.l3_est["hidden"] else f"L3-bound +{lp.l3_est['exposed_cycles']:,}"


def _l3_section(plan: NetworkPlan) -> dict:
    """L3 used/capacity, the params image, spilled tensors, stream/stage buffers, traffic per frame."""
    streamed = [lp for lp in plan.layers if lp.params_home == "l3"]
    l2_l3 = {b.name: b.size for b in plan.l2_buffers if b.kind in ("l3_stream", "l3_stage")}
    return {"used": plan.l3_used, "capacity": plan.l3_capacity, "image_bytes": plan.l3_image_bytes,
            "streamed_layers": [lp.name for lp in streamed],
            "spilled_tensors": [b.name for b in plan.l3_buffers if b.kind == "activation"],
            "spilled_bytes": sum(b.size for b in plan.l3_buffers if b.kind == "activation"),
            "l2_buffers": l2_l3, "buffers": [dict(b.__dict__) for b in plan.l3_buffers],
            "traffic_bytes_per_frame": sum(lp.l3_est.get("l3_bytes", 0) for lp in plan.layers),
            "copy_cycles_per_frame": sum(lp.l3_est.get("l3_cycles", 0) for lp in plan.layers),
            "exposed_cycles_per_frame": sum(lp.l3_est.get("exposed_cycles", 0) for lp in plan.layers),
            "l3_bound_layers": [lp.name for lp in plan.layers if lp.l3_est and not lp.l3_est["hidden"]],
            "label": cost.LABEL}


def _pct(part: float, whole: float) -> str:
    return f"{100.0 * part / whole:.1f} %"


def summary_lines(data: dict) -> list[tuple[str, str]]:
    t, l1, l2, est = data["target"], data["l1"], data["l2"], data["est"]
    others = "; ".join(f"{name}: FC {p['fc_mhz']} / cluster {p['cluster_mhz']} MHz @ {p['vdd_v']:.1f} V"
                       for name, p in t["op_points"].items() if name != t["op_point"])
    w = data["weights"]
    weights_parts = " + ".join(f"{label} {w[k]:,} B" for k, label in
                               (("weight", "int8 weights"), ("kappa_lambda", "kappa/lambda"), ("lut", "LUTs")) if w.get(k))
    fps = "; ".join(f"{f:,.1f} frames/s @ {t['op_points'][n]['cluster_mhz']} MHz ({n})"
                    for n, f in est["fps_by_op_point"].items() if n != t["op_point"])
    lines = [
        ("target", f"{t['name']}, {t['cores']} cluster cores, L1 tiles "
                   f"{'double' if t['double_buffer'] else 'single'}-buffered"
                   + (f", overrides {t['overrides']}" if t["overrides"] else "")),
        ("clocks", f"op point {t['op_point']}: FC {t['fc_mhz']} MHz, cluster {t['cluster_mhz']} MHz @ {t['vdd_v']:.1f} V"
                   + (f" (other: {others})" if others else "")),
        ("L1 tiles", f"{l1['used']:,} B used of {l1['capacity']:,} B ({_pct(l1['used'], l1['capacity'])}), "
                     f"peak layer {l1['peak_layer']} [L1 {l1['total']:,} B - core stacks {l1['stacks']:,} B]"),
        ("L2", f"{l2['used']:,} B used of {l2['capacity']:,} B ({_pct(l2['used'], l2['capacity'])}); lower bound "
               f"{l2['lower_bound']:,} B, overhead {l2['overhead_pct']:.1f} %"),
        ("", " + ".join(f"{label} {l2['breakdown'][k]:,} B" for k, label in L2_PARTS) + f" (arena peak layer {l2['peak_layer']})"),
        ("", f"code and runtime: {l2['code_and_runtime_source']}"),
        ("weights", f"{data['weights_bytes']:,} B" + (f" ({weights_parts})" if weights_parts else "")),
        ("MACs", f"{data['total_macs']:,} MAC"),
        ("est. cycles", f"{est['cycles_per_frame']:,} cycles/frame, {est['mac_per_cycle']:.2f} MAC/cycle "
                        f"({est['peak_pct']:.1f} % of the {est['peak_mac_per_cycle']} MAC/cycle peak) [ESTIMATE]"),
        ("est. fps", f"{est['fps']:,.1f} frames/s @ {t['cluster_mhz']} MHz ({t['op_point']})"
                     + (f"; {fps}" if fps else "") + " [ESTIMATE]"),
    ]
    l3 = data["l3"]
    if l3["capacity"]:
        stream = " + ".join(f"{n} {b:,} B" for n, b in l3["l2_buffers"].items())
        lines[7:7] = [
            ("L3", f"{l3['used']:,} B used of {l3['capacity']:,} B HyperRAM ({_pct(l3['used'], l3['capacity'])}): params image "
                   f"{l3['image_bytes']:,} B ({len(l3['streamed_layers'])} layers streamed) + spilled activations "
                   f"{l3['spilled_bytes']:,} B ({len(l3['spilled_tensors'])} tensors); in L2: {stream}"),
            ("", f"L3 traffic {l3['traffic_bytes_per_frame']:,} B/frame, copies {l3['copy_cycles_per_frame']:,} cycles/frame, "
                 f"{l3['exposed_cycles_per_frame']:,} exposed (L3-bound: {', '.join(l3['l3_bound_layers']) or 'none'}) "
                 "[ESTIMATE]"),
        ]
    ref = est["reference"]
    if ref:
        ratio = ref["ratio_paper_over_estimate"]
        how = f"{ratio:.2f}x fewer cycles than measured" if ratio >= 1 else f"{1 / ratio:.2f}x more cycles than measured"
        lines.append(("paper", f"{ref['cycles_per_frame']:,} cycles/frame measured ({ref['fps']:.0f} frames/s @ "
                               f"{ref['cluster_mhz']} MHz; {ref['source']}); this estimate is {how}"))
    return lines


def _table_cells(data: dict) -> tuple[list[str], list[list[str]]]:
    columns = COLUMNS + (L3_COLUMNS if data["l3"]["capacity"] else [])
    headers = [h for _, h, _ in columns]
    rows = []
    for layer in data["layers"]:
        row = []
        for key, _, fmt in columns:
            value = layer[key]
            row.append(_hwc(value) if key == "tile" else fmt.format(value))
        rows.append(row)
    return headers, rows


def render_text(data: dict) -> str:
    name = data["graph"] + (f" ({data['source']})" if data["source"] else "")
    out = [f"d2d-deploy report: {name} on {data['target']['name']}",
           "  cycles and frame rates are ESTIMATES of the GAP8 cost model (d2d_deploy/planner/cost.py), not measurements"]
    width = max(len(k) for k, _ in summary_lines(data))
    out += [f"{k:<{width}} : {v}" if k else f"{'':<{width}}   {v}" for k, v in summary_lines(data)]
    headers, rows = _table_cells(data)
    widths = [max(len(c) for c in col) for col in zip(headers, *rows)]
    left = {"layer", "op", "params", "L3 copy"}

    def fmt(cells):
        return "  ".join(c.ljust(w) if h in left else c.rjust(w) for c, w, h in zip(cells, widths, headers))

    out += ["", fmt(headers), fmt(["-" * w for w in widths])] + [fmt(r) for r in rows]
    return "\n".join(out) + "\n"


def render_markdown(data: dict) -> str:
    name = data["graph"] + (f" (`{data['source']}`)" if data["source"] else "")
    out = [f"# Deployment report: {name} on {data['target']['name']}", "",
           "Cycles and frame rates are **ESTIMATES** of the GAP8 cost model, not measurements.", ""]
    out += [f"- **{k}**: {v}" if k else f"  {v}" for k, v in summary_lines(data)]
    headers, rows = _table_cells(data)
    right = [h not in ("layer", "op", "params", "L3 copy") for h in headers]
    out += ["", "| " + " | ".join(headers) + " |", "|" + "|".join("---:" if r else ":---" for r in right) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out) + "\n"


def render_csv(data: dict) -> str:
    """One row per layer; units in the header; tile as HxWxC."""
    keys = ["name", "op", "in_shape", "out_shape", "macs", "weights_bytes", "tile", "n_tiles", "order", "l1_bytes",
            "dma_bytes", "est_cycles", "est_compute_cycles", "est_dma_cycles", "est_mac_per_cycle", "est_peak_pct",
            "params_home", "params_bytes", "l3_bytes", "l3_cycles", "l3_exposed_cycles", "l3_hidden", "row_groups"]
    units = {"macs": "MAC", "weights_bytes": "B", "l1_bytes": "B", "dma_bytes": "B", "est_cycles": "cycles",
             "est_compute_cycles": "cycles", "est_dma_cycles": "cycles", "est_mac_per_cycle": "MAC/cycle",
             "est_peak_pct": "%", "params_bytes": "B", "l3_bytes": "B", "l3_cycles": "cycles",
             "l3_exposed_cycles": "cycles"}
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow([f"{k} [{units[k]}]" if k in units else k for k in keys])
    for layer in data["layers"]:
        writer.writerow([_hwc(layer[k]) if k == "tile" else
                         (f"{layer[k]:.4f}" if isinstance(layer[k], float) else layer[k]) for k in keys])
    return buf.getvalue()


def write_plots(data: dict, plan: NetworkPlan, out_dir: str | Path) -> list[Path]:
    """l2_plan.png (buffers over layer-time x offset) and est_cycles.png; returns the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker
    from matplotlib.patches import Rectangle

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    names = [lp["name"] for lp in data["layers"]]
    colors = {"input": "tab:orange", "activation": "tab:blue", "weights": "tab:gray", "l3_stream": "tab:green",
              "l3_stage": "tab:purple"}
    fig, ax = plt.subplots(figsize=(9, 5))
    for buf in plan.l2_buffers:
        x0, x1 = buf.first, buf.last + 1
        ax.add_patch(Rectangle((x0, buf.offset / 1024), x1 - x0, buf.size / 1024, facecolor=colors[buf.kind],
                               edgecolor="black", linewidth=0.5, alpha=0.8))
        if buf.kind != "weights" and buf.size / 1024 > 0.03 * plan.l2_arena_bytes / 1024:
            ax.text((x0 + x1) / 2, (buf.offset + buf.size / 2) / 1024, buf.name, ha="center", va="center", fontsize=7)
    top = (plan.l2_arena_bytes + plan.l2_weights_bytes) / 1024
    ax.axhline(plan.l2_arena_bytes / 1024, color="black", linestyle=":", linewidth=0.8)
    ax.set_xlim(-1, len(names))
    ax.set_ylim(0, top * 1.05)
    ax.set_xticks([i + 0.5 for i in range(-1, len(names))], ["(camera)"] + names, rotation=45, ha="right")
    ax.set_xlabel("layer (time)")
    ax.set_ylabel("L2 offset [KiB]")
    ax.set_title(f"L2 plan: arena {plan.l2_arena_bytes:,} B + weights {plan.l2_weights_bytes:,} B "
                 f"(+ code reserve {plan.l2_code_reserve:,} B)")
    kinds = [k for k in colors if any(b.kind == k for b in plan.l2_buffers)]
    ax.legend(handles=[Rectangle((0, 0), 1, 1, facecolor=colors[k]) for k in kinds], labels=kinds, fontsize=8)
    fig.tight_layout()
    paths = [out_dir / "l2_plan.png", out_dir / "est_cycles.png"]
    _save(fig, paths[0])
    fig, ax = plt.subplots(figsize=(9, 4))
    cycles = [lp["est_cycles"] for lp in data["layers"]]
    ax.bar(names, cycles, color="tab:blue")
    for i, lp in enumerate(data["layers"]):
        ax.text(i, cycles[i], f"{lp['est_mac_per_cycle']:.1f} MAC/c", ha="center", va="bottom", fontsize=7)
    ax.set_ylabel("estimated cluster cycles")
    ax.yaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{v:,.0f}"))
    ax.set_title(f"ESTIMATE: {data['est']['cycles_per_frame']:,} cycles/frame, {data['est']['fps']:.1f} frames/s "
                 f"@ {data['target']['cluster_mhz']} MHz")
    ax.tick_params(axis="x", rotation=45)
    fig.tight_layout()
    _save(fig, paths[1])
    plt.close("all")
    return paths


def _save(fig, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    write_bytes_atomic(path, buf.getvalue())
