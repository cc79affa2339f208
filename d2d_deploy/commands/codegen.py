"""`d2d-deploy codegen model.q.onnx --target gap8 --out build/gap8 [--plan plan.json] [overrides]`.

Reads the integer ONNX, plans it for the target (or loads the given plan.json, made by
`d2d-deploy report --plan`) and generates the project (driver.back_end), and writes the self-contained C project atomically: network.h/.c,
one source per layer, weights, main.c + Makefile (GAP SDK), Makefile.host / Makefile.rv32 and
the runtime. Identical inputs give byte-identical files.
"""
from __future__ import annotations

from pathlib import Path

import click

from d2d_deploy.atomic import check_writable
from d2d_deploy.targets import target_from_options, target_options

PLANNING_OPTIONS = ("l1", "l2", "cores", "op_point")


@click.command()
@click.argument("model", type=click.Path(dir_okay=False))
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), required=True,
              help="Project directory to write (replaced atomically).")
@click.option("--plan", "plan_path", type=click.Path(dir_okay=False), default=None,
              help="Use this plan.json instead of planning (its target wins).")
@target_options
def codegen(model: str, out_dir: Path, plan_path: str | None, **target_kwargs) -> None:
    """Generate the C project (GAP8 + host + RV32 builds) for an integer model."""
    from d2d_deploy.codegen.project import write_project
    from d2d_deploy.driver import back_end
    from d2d_deploy.onnx_io import read_onnx
    from d2d_deploy.planner.plan import load_plan

    if plan_path and (any(target_kwargs[k] is not None for k in PLANNING_OPTIONS) or target_kwargs["no_double_buffer"]):
        raise click.UsageError("--l1/--l2/--cores/--op-point/--no-double-buffer apply when planning; "
                               "with --plan the plan's own target is used")
    check_writable(out_dir, "--out", "project")
    graph = read_onnx(model)
    if plan_path:
        art = back_end(graph, plan=load_plan(plan_path), model_name=model)
    else:
        art = back_end(graph, target_from_options(target_kwargs), model_name=model)
    plan, files = art.plan, art.files
    write_project(out_dir, files)
    n_layers = len(graph.layers)
    n_tiles = sum(len(lp.tiles) for lp in plan.layers)
    total = sum(len(v) for v in files.values())
    click.echo(f"wrote {out_dir}: {len(files)} files, {total:,} B ({n_layers} layers, {n_tiles} tiles, "
               f"{plan.target['cores']} core(s), L1 tile budget {plan.target['l1']['tile_budget_bytes']:,} B)")
    streamed = [lp.name for lp in plan.layers if lp.params_home == "l3"]
    spilled = [b.name for b in plan.l3_buffers if b.kind == "activation"]
    if streamed or spilled:
        click.echo(f"L3: {plan.l3_used:,} B: l3_image.bin {plan.l3_image_bytes:,} B (params of {len(streamed)} layer(s) "
                   f"streamed: {', '.join(streamed)}), {len(spilled)} activation tensor(s) spilled in row groups"
                   + (f": {', '.join(spilled)}" if spilled else ""))
