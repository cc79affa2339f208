"""quant.json: per layer the scales, shift, kappa/lambda ranges, int32 bound and margin, the
multiplier precision per channel (bits, and the margin over the gate of quant/int_params.py); the
calibration; the QAT history and the accuracy table when computed. Data first, then text.
"""
from __future__ import annotations

import math

import numpy as np

from d2d_deploy.ir import IntGraph
from d2d_deploy.quant.fakequant import QuantNet, weight_scale
from d2d_deploy.quant.int_params import INT32_LIMIT, MIN_MULTIPLIER_BITS, LayerProof


def _layer_entry(graph: IntGraph, q, stats: dict, proof: LayerProof | None) -> dict:
    layer = graph.layer(q.name)
    out = graph.tensor(q.output)
    entry = {
        "name": q.name, "op": q.op, "from": q.kind, "inputs": list(q.inputs),
        "in_scales": [graph.tensor(n).scale for n in q.inputs], "out_scale": out.scale,
        "out_dtype": out.dtype, "clamp": [layer.out_lo, layer.out_hi], "out_shape_hwc": list(out.shape),
        "calibration": {k: v for k, v in stats.get(q.output, {}).items() if k != "scale"},
    }
    if proof is None:
        return entry
    if q.weight is not None:
        w = q.weight.detach().double()
        s_w = weight_scale(w).numpy()
        entry["weight_range"] = [float(w.min()), float(w.max())]
        entry["weight_scale_range"] = [float(s_w.min()), float(s_w.max())]
    kappa_all = proof.kappas
    rel = float(proof.multiplier_rel_error.max())
    bits = np.where(proof.multiplier_matters, proof.multiplier_bits, np.inf)
    entry.update({
        "shift": proof.shift,
        "kappa_range": [int(kappa_all.min()), int(kappa_all.max())],
        "lambda_range": [int(proof.lambda_.min()), int(proof.lambda_.max())],
        "kappa_rel_error_max": rel,
        "multiplier_bits_per_channel": [None if not np.isfinite(b) else round(float(b), 2) for b in bits],
        "multiplier_bits_min": None if not np.isfinite(bits.min()) else float(bits.min()),
        "multiplier_bits_required": MIN_MULTIPLIER_BITS,
        "multiplier_margin_bits": None if not np.isfinite(bits.min()) else float(bits.min()) - MIN_MULTIPLIER_BITS,
        "max_abs_acc_max": int(proof.max_abs_acc.max()),
        "int32_bound": proof.worst_bound, "int32_bound_per_channel": [int(b) for b in proof.bound],
        "int32_margin_bits": proof.margin_bits, "int32_margin_ratio": INT32_LIMIT / max(proof.worst_bound, 1),
    })
    return entry


def build_report(graph: IntGraph, qnet: QuantNet, stats: dict, proofs: dict[str, LayerProof],
                 history=None, accuracy=None) -> dict:
    layers = [_layer_entry(graph, q, stats, proofs.get(q.name)) for q in qnet.qlayers]
    margins = [e["int32_margin_bits"] for e in layers if "int32_margin_bits" in e]
    report = {
        "graph": graph.name, "input_scale": graph.tensor(graph.input).scale,
        "input_shape_hwc": list(graph.tensor(graph.input).shape), "outputs": list(graph.outputs),
        "meta": graph.meta, "layers": layers,
        "summary": {"layers": len(graph.layers), "min_int32_margin_bits": min(margins) if margins else None,
                    "int32_limit": INT32_LIMIT},
    }
    decode = next((layer for layer in graph.layers if layer.op == "decode"), None)
    if decode is not None:
        report["decode"] = {"input": decode.inputs[0], "logit_scale": graph.tensor(decode.inputs[0]).scale,
                            **decode.attrs, "lut_range": [int(decode.lut.min()), int(decode.lut.max())]}
    if history is not None:
        report["qat"] = [{k: v for k, v in h.items() if k in ("epoch", "loss", "seconds")} for h in history]
    if accuracy is not None:
        report["accuracy"] = accuracy
    return report


def render_text(report: dict) -> str:
    lines = [f"quantized '{report['graph']}': input {'x'.join(map(str, report['input_shape_hwc']))} (HxWxC) "
             f"uint8, scale {report['input_scale']:.6g}; outputs {', '.join(report['outputs'])}"]
    lines.append(f"{'layer':<22}{'op':<9}{'out':<7}{'scale':>11}{'shift':>6}{'kappa':>20}{'int32 bound':>16}{'margin':>9}")
    for e in report["layers"]:
        kappa = f"{e['kappa_range'][0]}..{e['kappa_range'][1]}" if "kappa_range" in e else "-"
        bound = f"{e['int32_bound']:,}" if "int32_bound" in e else "-"
        margin = f"{e['int32_margin_bits']:.2f} b" if "int32_margin_bits" in e else "-"
        shift = str(e.get("shift", "-"))
        lines.append(f"{e['name']:<22}{e['op']:<9}{e['out_dtype']:<7}{e['out_scale']:>11.4g}{shift:>6}"
                     f"{kappa:>20}{bound:>16}{margin:>9}")
    m = report["summary"]["min_int32_margin_bits"]
    if m is not None:
        lines.append(f"int32 bound holds on every layer and channel; smallest margin {m:.2f} bits "
                     f"(ratio {2**m:.3g}) below 2^31")
    if "accuracy" in report:
        lines.append(render_accuracy(report["accuracy"]))
    return "\n".join(lines)


def _cell(v, digits: int = 4) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def render_accuracy(accuracy: dict) -> str:
    """Markdown: one table of the paper metrics per decode (a column per model), then the
    differences with their paired bootstrap intervals. The data comes from the task's
    accuracy_table hook (d2d_drone/accuracy.py) and names its metrics."""
    labels = accuracy["metrics"]
    ref = accuracy["reference_graph"]
    out = [f"accuracy on {accuracy['frames']} frames of {accuracy['data']} ({accuracy['n_in_view']} with the target "
           f"in view, scored); float logits enter the integer decode on the head grid of '{ref['name']}' "
           f"(scale {ref['head_scale']:.6g}, round half up, clamp {ref['head_clamp'][0]}..{ref['head_clamp'][1]})"]
    for dec, table in accuracy["decodes"].items():
        names = list(table["table"])
        out += ["", f"{dec} decode: {table['description']}",
                "| metric | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
        for key, label in labels.items():
            out.append(f"| {label} | " + " | ".join(_cell(table["table"][n][key]) for n in names) + " |")
    boot = accuracy["bootstrap"]
    out += ["", f"differences b - a, each with its {boot['level']:.0%} paired bootstrap interval ({boot['resamples']} "
                f"resamples of the {accuracy['frames']} frames, seed {boot['seed']}); ~ marks an interval that "
                "contains 0: a difference within the test set's resampling noise",
            "| b - a | " + " | ".join(labels.values()) + " |", "|---|" + "---|" * len(labels)]
    for d in accuracy["differences"]:
        a, b = d["a"], d["b"]
        name = (f"{b['model']} - {a['model']} ({a['decode']} decode)" if a["decode"] == b["decode"]
                else f"{a['model']}: {b['decode']} - {a['decode']} decode")
        cells = []
        for key in labels:
            m = d["metrics"][key]
            cells.append(f"{m['diff']:+.4f} [{m['lo']:+.4f}, {m['hi']:+.4f}]" + (" ~" if m["within_noise"] else ""))
        out.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def json_default(obj):
    """json `default=` for the report's numpy scalars/arrays and tuples."""
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, tuple):
        return list(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serializable")
