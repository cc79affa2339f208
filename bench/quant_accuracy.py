"""Accuracy of the quantized FCNN on the synthetic test set: float vs int8 vs int8 + QAT vs onnxruntime.

    python bench/quant_accuracy.py [--test-frames 2000 --calib-frames 256 --methods minmax,mse
                                    --qat-epochs 2 --qat-frames 2000 --threads 2]

Reads bench/out/fcnn.pt, train.h5 and test.h5 (written by bench/train_results.py). Columns:
  float       the checkpoint in float32 (decode_maps)
  int8 PTQ    the IntGraph run by the numpy integer simulator, integer decode included
  int8 QAT    the same after QAT fine-tuning of the fake-quant network (re-derived integers)
  ORT QDQ     onnxruntime.quantization.quantize_static (QDQ, per-channel int8 weights, uint8
              activations, MinMax) of the float model exported to ONNX, on the same calibration
              frames, decoded in float with decode_maps
Prints a markdown table of H2's paper_metrics and the goal checks (PTQ, else QAT, loses
<= 0.01 R2 on u, v, d and <= 0.01 LED AUC, both where the LED side is in view and on all
in-view frames; ours no worse than onnxruntime's); writes
bench/out/quant_accuracy.json and .md (or --out-dir).
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from d2d_drone.data import load_dataset
from d2d_drone.models import decode_maps, load_checkpoint
from d2d_deploy.quant import quantize_model
from d2d_drone.accuracy import accuracy_table
from d2d_deploy.quant.report import render_accuracy

OUT = Path(__file__).resolve().parent / "out"
GOAL = 0.01  # max loss of R2 (u, v, d) and of LED AUC


def ort_qdq_predict(model, calib_images: np.ndarray, test_images: np.ndarray, batch: int = 64) -> dict:
    """onnxruntime static QDQ quantization of the float model -> (u, v, d, led) on the test frames."""
    import onnxruntime as ort
    from onnxruntime.quantization import (CalibrationDataReader, CalibrationMethod, QuantFormat, QuantType,
                                          quantize_static)

    class Reader(CalibrationDataReader):
        def __init__(self):
            self.batches = iter([{"x": (calib_images[i:i + 16, None].astype(np.float32) / 255)}
                                 for i in range(0, len(calib_images), 16)])

        def get_next(self):
            return next(self.batches, None)

    with tempfile.TemporaryDirectory() as tmp:
        fp, qp = Path(tmp) / "fcnn.onnx", Path(tmp) / "fcnn.qdq.onnx"
        torch.onnx.export(model, (torch.zeros(1, 1, 160, 160),), str(fp), dynamo=False, input_names=["x"],
                          output_names=["logits"], dynamic_axes={"x": {0: "n"}, "logits": {0: "n"}}, opset_version=17)
        quantize_static(str(fp), str(qp), Reader(), quant_format=QuantFormat.QDQ, per_channel=True,
                        activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                        calibrate_method=CalibrationMethod.MinMax)
        session = ort.InferenceSession(str(qp), providers=["CPUExecutionProvider"])
        logits = np.concatenate([session.run(None, {"x": test_images[i:i + batch, None].astype(np.float32) / 255})[0]
                                 for i in range(0, len(test_images), batch)])
    out = decode_maps(torch.from_numpy(logits), d_max=model.config.d_max, cell_px=8)
    return {k: out[k].numpy().astype(np.float64) for k in ("u", "v", "d", "led")}


def goal_rows(models: dict) -> list[str]:
    ref = models["float"]

    def losses(m):
        return {"u": ref["u"]["r2"] - m["u"]["r2"], "v": ref["v"]["r2"] - m["v"]["r2"],
                "d": ref["d"]["r2"] - m["d"]["r2"], "led_auc": ref["led_auc"] - m["led_auc"],
                "led_auc_visible": ref["led_auc_visible"] - m["led_auc_visible"]}

    keys = ("u", "v", "d", "led_auc_visible", "led_auc")
    rows = ["| variant | R2 loss u | R2 loss v | R2 loss d | LED AUC loss (LED side in view) | LED AUC loss (all) "
            "| within 0.01 |", "|---|---|---|---|---|---|---|"]
    for name, m in models.items():
        if name == "float":
            continue
        loss = losses(m)
        ok = all(v <= GOAL for v in loss.values())
        rows.append(f"| {name} | " + " | ".join(f"{loss[k]:+.4f}" for k in keys) +
                    f" | {'yes' if ok else 'NO'} |")
    if "ORT QDQ" in models:  # ours vs onnxruntime: loss minus ORT's loss (<= 0: ours no worse)
        ort = losses(models["ORT QDQ"])
        rows += ["", "| ours minus ORT QDQ (loss) | u | v | d | LED AUC (LED side in view) | LED AUC (all) |",
                 "|---|---|---|---|---|---|"]
        for name, m in models.items():
            if name.startswith("int8"):
                loss = losses(m)
                rows.append(f"| {name} | " + " | ".join(f"{loss[k] - ort[k]:+.4f}" for k in keys)
                            + " |")
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default=str(OUT / "fcnn.pt"))
    ap.add_argument("--train", default=str(OUT / "train.h5"))
    ap.add_argument("--test", default=str(OUT / "test.h5"))
    ap.add_argument("--test-frames", type=int, default=2000)
    ap.add_argument("--calib-frames", type=int, default=256)
    ap.add_argument("--methods", default="minmax,mse", help="PTQ calibration methods (comma separated)")
    ap.add_argument("--qat-epochs", type=int, default=2)
    ap.add_argument("--qat-frames", type=int, default=2000)
    ap.add_argument("--qat-lr", type=float, default=1e-4)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--out-dir", default=str(OUT), help="where quant_accuracy.json/.md go")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    for path in (args.checkpoint, args.train, args.test):
        if not Path(path).exists():
            sys.exit(f"missing {path}: run bench/train_results.py first")
    t0 = time.perf_counter()
    model = load_checkpoint(args.checkpoint, expect_arch="fcnn")
    calib = load_dataset(args.train, max_frames=args.calib_frames).image
    test = load_dataset(args.test, max_frames=args.test_frames)
    graphs, reports = {}, {}
    for method in args.methods.split(","):
        result = quantize_model(model, calib, method=method, progress=True)
        graphs[f"int8 PTQ {method}"] = result.graph
        reports[method] = result.report
    best_method = args.methods.split(",")[0]
    if args.qat_epochs > 0:
        train = load_dataset(args.train, split=0, max_frames=args.qat_frames)
        qat = quantize_model(load_checkpoint(args.checkpoint), calib, method=best_method, qat_epochs=args.qat_epochs,
                             qat_data=train, qat_lr=args.qat_lr, progress=True)
        graphs[f"int8 QAT {best_method}"] = qat.graph
        reports["qat"] = qat.report
    extra = {"ORT QDQ": ort_qdq_predict(model, calib, test.image)}
    table = accuracy_table(model, graphs, test, extra=extra, label=args.test, progress=True)
    text = "\n".join([render_accuracy(table), "", *goal_rows(table["models"]), "",
                      f"calibration: first {len(calib)} frames of {args.train}; QAT: {args.qat_epochs} epochs on "
                      f"{args.qat_frames} training frames, lr {args.qat_lr}; wall {time.perf_counter() - t0:.0f} s"])
    print(text)
    out_dir = Path(args.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "quant_accuracy.json").write_text(json.dumps({"table": table, "args": vars(args),
                                                         "min_margin_bits": {k: r["summary"]["min_int32_margin_bits"]
                                                                             for k, r in reports.items()}},
                                                        indent=2, default=float) + "\n")
    (out_dir / "quant_accuracy.md").write_text(text + "\n")


if __name__ == "__main__":
    main()
