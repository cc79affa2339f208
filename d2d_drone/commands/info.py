"""`d2d-deploy info --arch fcnn`: layer list, MACs and parameter counts, computed from the model."""
from __future__ import annotations

import json

import click

from d2d_drone.models import ARCHS, build_model, count_macs, count_params


@click.command()
@click.option("--arch", type=click.Choice(sorted(ARCHS)), default="fcnn", show_default=True)
@click.option("--width", type=float, default=None, help="FCNN width multiplier.")
@click.option("--input-size", type=int, default=None, help="FCNN square input size (pixels).")
@click.option("--json", "as_json", is_flag=True, help="Print JSON instead of a table.")
def info(arch: str, width: float | None, input_size: int | None, as_json: bool) -> None:
    """Print the architecture: per-layer output shape, MACs, weights; totals."""
    config = {k: v for k, v in {"width": width, "input_size": input_size}.items() if v is not None}
    if config and arch != "fcnn":
        raise click.UsageError("--width/--input-size apply to --arch fcnn only")
    model = build_model(arch, config)
    rows = count_macs(model)
    params = count_params(model)
    total = sum(r["macs"] for r in rows)
    if as_json:
        click.echo(json.dumps({"arch": arch, "input_chw": list(model.input_shape), "layers": rows,
                               "total_macs": total, **params}, indent=2))
        return
    click.echo(f"arch {arch}, input {model.input_shape[1]}x{model.input_shape[2]}x{model.input_shape[0]} (HxWxC)")
    click.echo(f"{'layer':<16}{'op':<8}{'out (HxWxC)':>16}{'MAC':>14}{'weights':>10}")
    for r in rows:
        shape = "x".join(str(s) for s in r["out_hwc"])
        click.echo(f"{r['name']:<16}{r['op']:<8}{shape:>16}{r['macs']:>14,}{r['weights']:>10,}")
    click.echo(f"total: {total:,} MAC, {params['conv_weights']:,} conv weights, {params['params']:,} parameters")
