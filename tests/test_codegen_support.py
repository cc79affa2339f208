"""Helpers shared by tests/test_codegen*.py (no tests here): make, build and run projects.

Compiling gap8_runtime's kernels dominates a build (seconds under ASan), and those sources are
byte-identical in every generated project (copied from gap8_runtime/), so the first project
built per backend donates its runtime objects to the next one: make then compiles only the
network-specific files. Everything else goes through the same code paths as the CLI.
"""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

from d2d_deploy.codegen import build as cbuild
from d2d_deploy.codegen.emit import generate
from d2d_deploy.codegen.project import write_project
from d2d_deploy.planner.plan import plan_network
from d2d_deploy.targets import load_target
from d2d_deploy.verify import verify_backend

_DONORS: dict[str, Path] = {}


def make_project(out: Path, graph, overrides: dict | None = None, model_name: str = "model.q.onnx") -> Path:
    plan = plan_network(graph, load_target("gap8", overrides or {}))
    write_project(out, generate(graph, plan, model_name=model_name))
    return out


def copy_project(src: Path, dst: Path) -> Path:
    """A copy of a generated project without its builds (to edit its C for a fault test)."""
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("build-*"))
    return dst


def verify_host(onnx: Path, project: Path, inputs: int) -> subprocess.CompletedProcess:
    """`d2d-deploy verify --backend host` of a built project, as the user runs it."""
    return subprocess.run([sys.executable, "-m", "d2d_deploy", "verify", str(onnx), "--build", str(project),
                           "--backend", "host", "--inputs", str(inputs)], capture_output=True, text=True)


def build_shared(project: Path, backend: str) -> Path:
    """cbuild.build, reusing the runtime objects of the first project built for `backend`."""
    donor = _DONORS.get(backend)
    build_dir = cbuild.BUILD_DIRS[backend]
    if donor is not None and donor != project and donor.exists() and _same_runtime(donor, project, backend):
        src = donor / build_dir / "runtime"
        for obj in sorted(src.rglob("*")):
            if obj.is_file():
                dst = project / build_dir / "runtime" / obj.relative_to(src)
                dst.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy(obj, dst)  # fresh mtime: newer than the project's sources
    program = cbuild.build(project, backend)
    _DONORS[backend] = project  # the latest build: its runtime is the likeliest to match the next
    return program


def _same_runtime(a: Path, b: Path, backend: str) -> bool:
    """Same runtime sources compiled with the same flags (e.g. the target's DMA counter define)."""
    files_a = sorted(p.relative_to(a) for p in (a / "runtime").rglob("*") if p.is_file())
    files_b = sorted(p.relative_to(b) for p in (b / "runtime").rglob("*") if p.is_file())

    def cflags(project: Path) -> str:
        text = (project / f"Makefile.{backend}").read_text()
        return text[text.index("CFLAGS"):text.index("BUILD =")]

    return (files_a == files_b and cflags(a) == cflags(b)
            and all((a / f).read_bytes() == (b / f).read_bytes() for f in files_a))


def frames(graph, n: int, seed: int = 0) -> np.ndarray:
    """n frames: all-zero, all-255 and checkerboard first (adversarial), then uniform random."""
    h, w, c = graph.tensor(graph.input).shape
    checker = (((np.arange(h)[:, None] + np.arange(w)[None, :]) % 2) * 255).astype(np.uint8)
    fixed = [np.zeros((h, w, c), np.uint8), np.full((h, w, c), 255, np.uint8), np.repeat(checker[..., None], c, 2)]
    rng = np.random.default_rng(seed)
    rand = [rng.integers(0, 256, (h, w, c), dtype=np.uint8) for _ in range(max(0, n - len(fixed)))]
    return np.stack((fixed + rand)[:n])


def run_and_compare(project: Path, backend: str, graph, images: np.ndarray):
    """(VerifyReport of the C against the simulator, RunResult)."""
    build_shared(project, backend)
    result = cbuild.run(project, backend, graph, images)
    return verify_backend(graph, images, result.outputs), result


def assert_exact(report) -> None:
    assert report.ok, "\n".join(report.render())
    assert [r.errors for r in report.layers] == [0] * len(report.layers)


def zoo_names() -> list[str]:
    from testnets import TEST_NETWORKS

    return sorted(TEST_NETWORKS)


def quantized_test_network(name: str):
    """A TEST_NETWORKS network, random-init, quantized on 8 random calibration frames."""
    from d2d_deploy import quantize
    from testnets import TEST_NETWORKS

    factory, shape = TEST_NETWORKS[name]
    return quantize(factory(seed=0), calib="random", input_shape=shape, calib_frames=8, progress=False)
