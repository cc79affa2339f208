"""`d2d-deploy quantize`: a float model -> the integer ONNX (model.q.onnx) and quant.json.

    d2d-deploy quantize --checkpoint model.pt --calib data.h5 --out model.q.onnx [--report quant.json]
    d2d-deploy quantize --model pkg.mod:factory [--checkpoint state_dict.pt] --input-shape C,H,W \\
                        --calib random --out net.q.onnx

Everything is computed first and written last (temp files + rename): on an error nothing is written.
"""
from __future__ import annotations

from contextlib import ExitStack
from pathlib import Path

import click

from d2d_deploy.atomic import atomic_path, check_writable, write_json_atomic
from d2d_deploy.errors import QuantizationError


def parse_input_shape(text: str | None) -> tuple[int, int, int] | None:
    if text is None:
        return None
    parts = text.replace("x", ",").split(",")
    try:
        shape = tuple(int(p) for p in parts)
    except ValueError:
        shape = ()
    if len(shape) != 3 or min(shape) <= 0:
        raise QuantizationError(f"--input-shape '{text}': expected C,H,W as three positive integers, e.g. 1,160,160")
    return shape


@click.command()
@click.option("--checkpoint", type=click.Path(dir_okay=False), help="d2d_deploy checkpoint (or a state_dict with --model).")
@click.option("--model", "model_spec", help="package.module:factory returning the torch module (cwd/PYTHONPATH).")
@click.option("--arch", help="Expected arch of the checkpoint (fcnn, frontnet).")
@click.option("--input-shape", help="C,H,W of the model input (for --model without an input_shape attribute).")
@click.option("--calib", required=True, help="Calibration frames: an .h5 dataset, or 'random' (uniform uint8).")
@click.option("--calib-frames", type=click.IntRange(min=0), default=None, help="Calibration frames to use [256].")
@click.option("--method", type=click.Choice(["minmax", "percentile", "mse"]), default="minmax", show_default=True)
@click.option("--input-scale", type=float, default=1.0 / 255.0, show_default="1/255",
              help="Real value of one input LSB as the float network was trained (uint8 * scale).")
@click.option("--qat-epochs", type=click.IntRange(min=0), default=0, show_default=True, help="QAT fine-tune epochs.")
@click.option("--data", "qat_data", type=click.Path(dir_okay=False), help="Training data for QAT (.h5).")
@click.option("--qat-lr", type=float, default=1e-4, show_default=True)
@click.option("--qat-frames", type=click.IntRange(min=1), default=None, help="Use only the first N training frames.")
@click.option("--eval-data", type=click.Path(dir_okay=False), help="Test set: add the float vs int8 accuracy table (FCNN).")
@click.option("--eval-frames", type=click.IntRange(min=1), default=None)
@click.option("--seed", type=int, default=0, show_default=True,
              help="Seeds the random calibration frames, QAT and the random init of a --model factory.")
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="Integer ONNX to write (model.q.onnx).")
@click.option("--report", "report_path", type=click.Path(dir_okay=False), help="quant.json to write.")
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON instead of text.")
@click.option("--quiet", is_flag=True, help="No progress bars.")
def quantize(checkpoint, model_spec, arch, input_shape, calib, calib_frames, method, input_scale, qat_epochs, qat_data,
             qat_lr, qat_frames, eval_data, eval_frames, seed, out, report_path, as_json, quiet) -> None:
    """Fold BN, calibrate, derive int8 parameters with the int32 overflow proof (opt. QAT) -> integer ONNX."""
    import json

    from d2d_deploy.onnx_io import write_onnx
    from d2d_deploy.quant.api import quantize_model
    from d2d_deploy.quant.report import json_default, render_text

    shape = parse_input_shape(input_shape)
    if checkpoint is None and model_spec is None:
        raise QuantizationError("no model: give --checkpoint model.pt or --model package.module:factory")
    for flag, path in (("--out", out), ("--report", report_path)):
        if path is not None and not Path(path).resolve().parent.is_dir():
            raise QuantizationError(f"{flag} '{path}': directory '{Path(path).parent}' does not exist")
        if path is not None:
            check_writable(path, flag)
    result = quantize_model(checkpoint, calib, input_shape=shape, method=method, calib_frames=calib_frames,
                            input_scale=input_scale, qat_epochs=qat_epochs, qat_data=qat_data, qat_lr=qat_lr,
                            qat_frames=qat_frames, seed=seed, model_spec=model_spec, arch=arch,
                            eval_data=eval_data, eval_frames=eval_frames, progress=not quiet)
    # both files are renamed into place only after both are written
    with ExitStack() as commit:
        write_onnx(result.graph, commit.enter_context(atomic_path(out)))
        if report_path is not None:
            write_json_atomic(commit.enter_context(atomic_path(report_path)), result.report, default=json_default)
    click.echo(json.dumps(result.report, indent=2, default=str) if as_json else render_text(result.report))
    click.echo(f"wrote {out}" + (f" and {report_path}" if report_path else ""), err=True)
