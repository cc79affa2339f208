"""Accuracy of the quantized FCNN on the synthetic test set, like for like: float vs int8 vs QAT vs onnxruntime.

    python bench/quant_accuracy.py [--test-frames 2000 --calib-frames 256 --methods minmax,mse
                                    --qat-epochs 2 --qat-frames 2000 --resamples 1000 --threads 2]

Reads bench/out/fcnn.pt, train.h5 and test.h5 (written by bench/train_results.py). Columns:
  float          the checkpoint in float32
  int8 PTQ       the IntGraph run by the numpy integer simulator
  int8 QAT       the same after QAT fine-tuning of the fake-quant network (re-derived integers)
  ORT QDQ u8     onnxruntime.quantization.quantize_static of the float model exported to ONNX:
                 QDQ, per-channel symmetric int8 weights, asymmetric uint8 activations, MinMax
  ORT QDQ s8     the same with symmetric int8 activations (ActivationSymmetric)
Calibration (ours and onnxruntime's, the same frames) and QAT use the first frames of the
checkpoint's training split (d2d_drone/training_split.py: the frames `d2d-deploy train` trained
on, no validation frame). Every column is scored under both decodes (d2d_drone/accuracy.py):
the integer decode (float and ORT logits rounded to the int8 PTQ head grid, then sim.decode)
and the float decode (decode_maps; for int8 of q * s, the float-sigmoid pitfall). Every
difference carries a paired bootstrap interval over the test frames (d2d_drone/bootstrap.py).
Prints the markdown tables and the goal checks (PTQ, else QAT, loses <= 0.01 R2 on u, v, d and
<= 0.01 LED AUC under the integer decode, both where the LED side is in view and on all in-view
frames); writes bench/out/quant_accuracy.json and .md (or --out-dir).
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from d2d_deploy.quant import quantize_model
from d2d_deploy.quant.report import render_accuracy
from d2d_drone.accuracy import accuracy_table
from d2d_drone.data import load_dataset
from d2d_drone.evaluate import write_json
from d2d_drone.models import load_checkpoint
from d2d_drone.training_split import training_frames

OUT = Path(__file__).resolve().parent / "out"
GOAL = 0.01  # max loss of R2 (u, v, d) and of LED AUC
GOAL_METRICS = {"u_r2": "R2 u", "v_r2": "R2 v", "d_r2": "R2 d", "led_auc_visible": "LED AUC (LED side in view)",
                "led_auc": "LED AUC (all)"}
ORT_VARIANTS = {"ORT QDQ u8": {"activation": "QUInt8", "symmetric": False},
                "ORT QDQ s8 sym": {"activation": "QInt8", "symmetric": True}}


def ort_qdq_logits(model, calib_images: np.ndarray, test_images: np.ndarray, activation: str, symmetric: bool,
                   batch: int = 64) -> np.ndarray:
    """onnxruntime static QDQ quantization of the float model -> its head logits [N, 3, h, w] on the test frames."""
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
                        activation_type=getattr(QuantType, activation), weight_type=QuantType.QInt8,
                        calibrate_method=CalibrationMethod.MinMax,
                        extra_options={"ActivationSymmetric": symmetric, "WeightSymmetric": True})
        session = ort.InferenceSession(str(qp), providers=["CPUExecutionProvider"])
        return np.concatenate([session.run(None, {"x": test_images[i:i + batch, None].astype(np.float32) / 255})[0]
                               for i in range(0, len(test_images), batch)])


def goal_rows(table: dict) -> list[str]:
    """Loss of each int8 column against float under the integer decode, with its interval."""
    rows = ["| variant (integer decode) | " + " | ".join(f"{v} loss" for v in GOAL_METRICS.values())
            + " | within 0.01 | within 0.01 at the interval's worse end |", "|---|" + "---|" * (len(GOAL_METRICS) + 2)]
    for d in table["differences"]:
        a, b = d["a"], d["b"]
        if not (a == {"decode": "integer", "model": "float"} and b["decode"] == "integer"
                and b["model"].startswith("int8")):
            continue
        m = {k: d["metrics"][k] for k in GOAL_METRICS}  # loss = -(b - a), so its interval is [-hi, -lo]
        cells = [f"{-v['diff']:+.4f} [{-v['hi']:+.4f}, {-v['lo']:+.4f}]" for v in m.values()]
        ok = all(-v["diff"] <= GOAL for v in m.values())
        ok_worst = all(-v["lo"] <= GOAL for v in m.values())
        rows.append(f"| {b['model']} | " + " | ".join(cells) + f" | {'yes' if ok else 'NO'} | {'yes' if ok_worst else 'NO'} |")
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
    ap.add_argument("--resamples", type=int, default=1000, help="bootstrap resamples of the test frames")
    ap.add_argument("--bootstrap-seed", type=int, default=0)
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
    train, rule = training_frames(args.train, args.checkpoint)
    calib = train.image[:args.calib_frames]
    test = load_dataset(args.test, max_frames=args.test_frames)
    graphs, reports = {}, {}
    for method in args.methods.split(","):
        result = quantize_model(model, calib, method=method, progress=True)
        graphs[f"int8 PTQ {method}"] = result.graph
        reports[method] = result.report
    best_method = args.methods.split(",")[0]
    if args.qat_epochs > 0:
        qat = quantize_model(load_checkpoint(args.checkpoint), calib, method=best_method, qat_epochs=args.qat_epochs,
                             qat_data=train.subset(np.arange(min(args.qat_frames, len(train)))), qat_lr=args.qat_lr,
                             progress=True)
        graphs[f"int8 QAT {best_method}"] = qat.graph
        reports["qat"] = qat.report
    extra = {name: ort_qdq_logits(model, calib, test.image, **variant) for name, variant in ORT_VARIANTS.items()}
    table = accuracy_table(model, graphs, test, extra_logits=extra, label=args.test, progress=True,
                           resamples=args.resamples, seed=args.bootstrap_seed)
    text = "\n".join([render_accuracy(table), "", *goal_rows(table), "",
                      f"calibration: the first {len(calib)} of the {len(train)} training frames of {args.train} "
                      f"({rule}); QAT: {args.qat_epochs} epochs on the first {min(args.qat_frames, len(train))} "
                      f"of them, lr {args.qat_lr}; wall {time.perf_counter() - t0:.0f} s"])
    print(text)
    out_dir = Path(args.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json({"table": table, "args": vars(args), "calibration_split": rule,
                "min_margin_bits": {k: r["summary"]["min_int32_margin_bits"] for k, r in reports.items()}},
               out_dir / "quant_accuracy.json")
    (out_dir / "quant_accuracy.md").write_text(text + "\n")


if __name__ == "__main__":
    main()
