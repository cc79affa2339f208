"""`d2d-deploy report model.q.onnx`: plan the network for a target and print budget + ESTIMATED speed.

Exit code 2 (error line naming the layer and bytes) when a layer misses L1 or the network L2,
so CI can gate on it. The L2 figure counts the arena, weights, tile tables and the code; the code
is the target's reserve (ESTIMATE), or measured from a built project's ELF with --build DIR. Outputs (--json/--csv/--md/--plan/--plots) are written atomically.
"""
from __future__ import annotations

import json

import click

from d2d_deploy.atomic import check_writable, write_text_atomic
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
@click.option("--build", "build_dir", type=click.Path(file_okay=False), default=None,
              help="A project codegen wrote for this model and plan, built for --backend: measure its program image.")
@click.option("--backend", default="rv32", show_default=True, help="Which build of --build to measure.")
def report(model: str, json_path, csv_path, md_path, plan_path, plots_dir, measured_path, build_dir, backend,
           **target_kwargs) -> None:
    """Tile every layer for L1, place L2, estimate cycles/frame and fps (ESTIMATE)."""
    from d2d_deploy.driver import back_end
    from d2d_deploy.errors import BudgetError
    from d2d_deploy.onnx_io import read_onnx  # onnx is imported only when a model is read
    from d2d_deploy.planner.plan import save_plan
    from d2d_deploy.planner.report import build_report, render_csv, render_markdown, render_text, write_plots

    target = target_from_options(target_kwargs)
    for flag, path, kind in (("--json", json_path, "file"), ("--csv", csv_path, "file"), ("--md", md_path, "file"),
                             ("--plan", plan_path, "file"), ("--plots", plots_dir, "dir")):
        if path is not None:
            check_writable(path, flag, kind)
    graph = read_onnx(model)
    plan = back_end(graph, target, codegen=False).plan
    image = measured_image(graph, plan, build_dir, backend) if build_dir else None
    data = build_report(graph, plan, source=model, image=image)
    if data["l2"]["used"] > data["l2"]["capacity"]:
        l2 = data["l2"]
        raise BudgetError(f"network needs {l2['used']:,} B of L2 measured ({l2['code_and_runtime_source']}); "
                          f"capacity {l2['capacity']:,} B, {l2['used'] - l2['capacity']:,} B over")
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


def measured_image(graph, plan, build_dir: str, backend: str) -> dict:
    """The program image of the project in build_dir, which must come from this graph and plan."""
    from d2d_deploy.codegen import program_image
    from d2d_deploy.codegen.build import check_project
    from d2d_deploy.errors import D2DError

    manifest = check_project(build_dir, graph)
    built = [entry["n_tiles"] for entry in manifest["layers"]]
    planned = [len(lp.tiles) for lp in plan.layers]
    if built != planned or manifest.get("l1_tile_budget_bytes") != plan.target["l1"]["tile_budget_bytes"]:
        raise D2DError(f"{build_dir}: generated with another plan (L1 tile budget {manifest.get('l1_tile_budget_bytes')} B, "
                       f"{sum(built)} tiles; this report plans {plan.target['l1']['tile_budget_bytes']} B, {sum(planned)} "
                       f"tiles); give report the same target options as codegen")
    return program_image.measure(build_dir, backend)
