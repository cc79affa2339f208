"""`d2d-deploy evaluate`: the paper's metrics of a checkpoint on a dataset (table, JSON, PNG plots)."""
from __future__ import annotations

from pathlib import Path

import click

from d2d_deploy.atomic import check_writable
from d2d_drone.evaluate import evaluate_checkpoint, render_table, write_json
from d2d_drone.pictures import write_pictures
from d2d_drone.plots import write_plots


@click.command()
@click.option("--checkpoint", type=click.Path(dir_okay=False, path_type=Path), required=True)
@click.option("--data", "data_path", type=click.Path(dir_okay=False, path_type=Path), required=True)
@click.option("--split", type=click.IntRange(0, 2), default=None, help="Only frames of this split (default: all).")
@click.option("--max-frames", type=click.IntRange(min=1), default=None)
@click.option("--json", "json_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Write the metrics report here.")
@click.option("--plots", "plots_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Write scatter, error histogram and LED ROC PNGs (FCNN: also test frames with the "
                   "target marked and one frame's output maps) into this directory.")
@click.option("--int8", "int8_model", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Integer model (model.q.onnx) whose predictions the frame pictures mark too.")
@click.option("--batch", type=click.IntRange(min=1), default=256, show_default=True)
def evaluate(checkpoint, data_path, split, max_frames, json_path, plots_dir, int8_model, batch) -> None:
    """Evaluate a checkpoint: R2/Pearson of u, v, d, image-space error vs the dummy, LED AUC."""
    if int8_model is not None and plots_dir is None:
        raise click.UsageError("--int8 marks the int8 predictions in the frame pictures: it needs --plots")
    for flag, path, kind in (("--json", json_path, "file"), ("--plots", plots_dir, "dir")):
        if path is not None:
            check_writable(path, flag, kind)
    report, pred, gt = evaluate_checkpoint(checkpoint, data_path, split=split, max_frames=max_frames, batch=batch)
    if int8_model is not None and report["arch"] != "fcnn":
        raise click.UsageError(f"--int8: the frame pictures are drawn for the FCNN, the checkpoint is {report['arch']}")
    if plots_dir is not None:
        report["plots"] = [str(p) for p in write_plots(pred, gt, report["metrics"], plots_dir,
                                                       **{k: report["camera"][k] for k in ("cx", "cy", "width", "height")},
                                                       title=f"{report['arch']} on {Path(data_path).name}")]
        if report["arch"] == "fcnn":
            report["plots"] += [str(p) for p in write_pictures(checkpoint, data_path, plots_dir, int8_model=int8_model,
                                                               split=split, max_frames=max_frames)]
    if json_path is not None:
        write_json(report, json_path)
    click.echo(render_table(report))
