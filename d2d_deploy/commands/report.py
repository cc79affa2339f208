"""`d2d-deploy report model.q.onnx`: plan the network for a target and print budget + ESTIMATED speed.

Exit code 2 (error line naming the layer and bytes) when a layer misses L1 or the network L2,
so CI can gate on it. Outputs (--json/--csv/--md/--plan/--plots) are written atomically.
"""
from __future__ import annotations

import json

import click

from d2d_deploy.atomic import write_text_atomic
from d2d_deploy.targets import target_from_options, target_options

_FILE = click.Path(dir_okay=False, writable=True)


@click.command()
@click.argument("model", type=click.Path(dir_okay=False))
@target_options
@click.option("--json", "json_path", type=_FILE, help="Write the report as JSON.")
@click.option("--csv", "csv_path", type=_FILE, help="Write the per-layer table as CSV.")
@click.option("--md", "md_path", type=_FILE, help="Write the report as Markdown.")
@click.option("--plan", "plan_path", type=_FILE, help="Write the NetworkPlan (plan.json) for codegen.")
@click.option("--plots", "plots_dir", type=click.Path(file_okay=False), help="Write PNG plots into this directory.")
@click.option("--measured", "measured_path", type=click.Path(dir_okay=False),
              help="verify --backend gvsoc --json output: print estimate vs GVSoC per layer (ratio).")
def report(model: str, json_path, csv_path, md_path, plan_path, plots_dir, measured_path, **target_kwargs) -> None:
    """Tile every layer for L1, place L2, estimate cycles/frame and fps (ESTIMATE)."""
    from d2d_deploy.onnx_io import read_onnx  # onnx is imported only when a model is read
    from d2d_deploy.driver import back_end
    from d2d_deploy.planner.plan import save_plan
    from d2d_deploy.planner.report import build_report, render_csv, render_markdown, render_text, write_plots

    target = target_from_options(target_kwargs)
    graph = read_onnx(model)
    plan = back_end(graph, target, codegen=False).plan
    data = build_report(graph, plan, source=model)
    click.echo(render_text(data), nl=False)
    if measured_path:
        from d2d_deploy.planner.measured import compare_measured, load_measured, render_measured

        data["measured"] = compare_measured(data, load_measured(measured_path))
        click.echo(render_measured(data["measured"]), nl=False)
    if json_path:
        write_text_atomic(json_path, json.dumps(data, indent=1) + "\n")
    if csv_path:
        write_text_atomic(csv_path, render_csv(data))
    if md_path:
        write_text_atomic(md_path, render_markdown(data))
    if plan_path:
        save_plan(plan, plan_path)
    if plots_dir:
        for path in write_plots(data, plan, plots_dir):
            click.echo(f"wrote {path}", err=True)
