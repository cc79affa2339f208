"""`d2d-deploy verify model.q.onnx --backend onnx --inputs N [--data test.h5] [--seed S] [--json verify.json]`.

Runs a backend (onnxruntime; host/rv32 C with --build) and the numpy simulator on the same
frames and compares every layer's output exactly: one line per layer, `conv1: Errors: 0
out of 204800` (elements x frames). A mismatch prints the first bad layer, frame, index,
actual and expected values and exits 1. --json writes the per-layer counts (atomically).
"""
from __future__ import annotations

from pathlib import Path

import click

from d2d_deploy.atomic import check_writable, write_json_atomic
from d2d_deploy.verify import available_backends


class BackendChoice(click.Choice):
    """The registered backends, read when --backend is parsed or --help shown (modules may register more)."""

    def __init__(self):  # no fixed list: `choices` is read each time
        self.case_sensitive = True

    @property
    def choices(self) -> list[str]:
        return sorted(available_backends())


@click.command()
@click.argument("model", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--backend", type=BackendChoice(), default="onnx", show_default=True,
              help="onnx: onnxruntime; the others run a build of the generated C (needs --build; gvsoc: "
                   "GVSoC gap8_revc, `make gvsoc`).")
@click.option("--inputs", "n_inputs", type=click.IntRange(min=1), default=8, show_default=True, help="Number of frames.")
@click.option("--data", type=click.Path(dir_okay=False), default=None, help="HDF5 dataset: its first N images (centre-cropped); default uniform random frames.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the random frames.")
@click.option("--json", "json_path", type=click.Path(dir_okay=False, path_type=Path), default=None, help="Write per-layer counts as JSON.")
@click.option("--build", "build_dir", type=click.Path(file_okay=False), default=None, help="Generated C project directory (host / rv32 / gvsoc backends).")
def verify(model: Path, backend: str, n_inputs: int, data: str | None, seed: int, json_path: Path | None, build_dir: str | None) -> None:
    """Compare a backend with the numpy simulator on every layer, bit for bit."""
    from d2d_deploy.errors import VerificationError
    from d2d_deploy.onnx_io import read_onnx
    from d2d_deploy.verify import get_backend, load_frames, run_verification

    if json_path is not None:
        check_writable(json_path, "--json")
    graph = read_onnx(model)
    run_backend = get_backend(backend)
    images = load_frames(graph, n_inputs, data=data, seed=seed)
    source = data if data else f"uniform random uint8, seed {seed}"
    click.echo(f"verify {model}: backend {backend}, {n_inputs} frame(s) ({source})")
    options = {"onnx_path": str(model), "build": build_dir, "seed": seed}
    report = run_verification(graph, images, run_backend, options)  # an int32 overflow is a ModelError (exit 2)
    for line in [*report.render(), *options.get("backend_report", [])]:
        click.echo(line)
    if json_path is not None:
        extra = {"backend_data": options["backend_data"]} if "backend_data" in options else {}
        write_json_atomic(json_path, {"model": str(model), "backend": backend, "source": source, **report.to_json(), **extra})
    if not report.ok:
        raise VerificationError(report.mismatch_line())
    click.echo(f"OK: {len(report.layers)} layers, {sum(r.elements for r in report.layers):,} elements, 0 errors")
