"""The cost model's ESTIMATE next to a GVSoC measurement, per layer (`report --measured`).

`compare_measured(report, verify_json)` pairs the layers of a `report` (build_report's dict)
with the per-layer cluster cycles of a `verify --backend gvsoc --json` file, by name, and
gives each pair's ratio measured / estimate; `render_measured` lays it out. The two must come
from the same model and target settings (tiles are the planner's in both): a layer missing
from either side is an error naming it.
"""
from __future__ import annotations

import json
from pathlib import Path

from d2d_deploy.errors import D2DError


def load_measured(path: str | Path) -> dict:
    """The "gvsoc" part of a verify --json file."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise D2DError(f"{path}: unreadable ({type(exc).__name__})") from None
    gvsoc = (data.get("backend_data") or {}).get("gvsoc")
    if gvsoc is None:
        raise D2DError(f"{path}: no GVSoC measurement (write it with `d2d-deploy verify --backend gvsoc --json`)")
    return gvsoc


def compare_measured(report: dict, measured: dict) -> dict:
    by_name = {e["name"]: e for e in measured["layers"]}
    names = [layer["name"] for layer in report["layers"]]
    missing = [n for n in names if n not in by_name] + [n for n in by_name if n not in names]
    if missing:
        raise D2DError(f"--measured: layer {missing[0]} is not in both the report and the measurement "
                       "(same model and target settings?)")
    rows = []
    for layer in report["layers"]:
        m = by_name[layer["name"]]
        rows.append({"name": layer["name"], "est_cycles": layer["est_cycles"], "measured_cycles": m["cycles"],
                     "ratio": m["cycles"] / layer["est_cycles"] if layer["est_cycles"] else None})
    est, got = report["est"]["cycles_per_frame"], measured["cycles_per_frame"]
    return {"label_estimate": report["est"]["label"], "label_measured": measured["label"], "layers": rows,
            "est_cycles_per_frame": est, "measured_cycles_per_frame": got, "ratio": got / est if est else None,
            "frames": measured["frames"]}


def render_measured(cmp: dict) -> str:
    lines = [f"estimate ({cmp['label_estimate']}) vs measurement ({cmp['label_measured']}, mean of "
             f"{cmp['frames']} frame(s)), cluster cycles:",
             f"{'layer':<14}{'estimate':>14}{'measured':>14}{'measured/est':>14}"]
    for r in cmp["layers"]:
        ratio = f"{r['ratio']:.2f}" if r["ratio"] is not None else "-"
        lines.append(f"{r['name']:<14}{r['est_cycles']:>14,.0f}{r['measured_cycles']:>14,.0f}{ratio:>14}")
    lines.append(f"{'frame':<14}{cmp['est_cycles_per_frame']:>14,.0f}{cmp['measured_cycles_per_frame']:>14,.0f}"
                 f"{cmp['ratio']:>14.2f}")
    return "\n".join(lines) + "\n"
