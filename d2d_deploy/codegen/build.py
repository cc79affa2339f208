"""Build and run a generated project on the host (gcc, ASan+UBSan) or RV32 (QEMU); read its dumps.

`build(project, backend)` runs the project's Makefile.<backend>; `run(project, backend,
images)` writes frames.bin in a temporary directory, runs the program there (host: the
executable; rv32: qemu-system-riscv32 with semihosting, whose file I/O works in QEMU's
working directory), and parses dump.bin into per-tensor int64 arrays shaped like the
simulator's, plus per-layer counters. The dump format is documented in verify_main.c.
A missing tool is a BuildError naming it and `make setup`; a failing compile or run is a
BuildError quoting the first error line (the full log is kept in the project's build dir).
"""
from __future__ import annotations

import json
import os
import shutil
import struct
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from d2d_deploy.codegen.project import MANIFEST
from d2d_deploy.errors import BuildError, D2DError
from d2d_deploy.ir import IntGraph
from d2d_deploy.runtime_build import QEMU_RV32

TOOLS = {"host": ("gcc", "make"), "rv32": ("riscv64-unknown-elf-gcc", "riscv64-unknown-elf-size", "qemu-system-riscv32", "make")}
BUILD_DIRS = {"host": "build-host", "rv32": "build-rv32"}
PROGRAMS = {"host": "prog", "rv32": "prog.elf"}
FRAMES_MAGIC, DUMP_MAGIC = b"D2DFRM01", b"D2DDMP01"
PERF_FIELDS = ("total", "kernel", "dma")
RUN_TIMEOUT_S = 1800
ERROR_MARKERS = ("error:", "runtime error:", "ERROR: AddressSanitizer", "SUMMARY:", "verify_main:", "undefined reference")


def require_tools(backend: str) -> None:
    for tool in TOOLS[backend]:
        if shutil.which(tool) is None:
            raise BuildError(f"{tool} not found (needed by the {backend} backend); run `make setup` to install it")


def read_manifest(project: Path) -> dict:
    path = Path(project) / MANIFEST
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise D2DError(f"{project}: not a generated project (no {MANIFEST}); run `d2d-deploy codegen` first") from None
    except (OSError, json.JSONDecodeError) as exc:
        raise D2DError(f"{path}: unreadable ({type(exc).__name__})") from None


def check_project(project: Path, graph: IntGraph) -> dict:
    """The manifest, after checking the project was generated from this very graph."""
    from d2d_deploy.codegen.emit import graph_fingerprint

    manifest = read_manifest(project)
    if manifest.get("graph_fingerprint") != graph_fingerprint(graph):
        raise D2DError(f"{project}: generated from another model ({manifest.get('model')}, graph "
                       f"{str(manifest.get('graph_fingerprint'))[:12]}); re-run `d2d-deploy codegen` for this model")
    return manifest


def _first_error(text: str) -> str:
    for line in text.splitlines():
        if any(marker in line for marker in ERROR_MARKERS):
            return line.strip()
    lines = [line for line in text.splitlines() if line.strip()]
    return lines[-1].strip() if lines else "(no output)"


def build(project: Path, backend: str, jobs: int = 2) -> Path:
    """Compile the project for `backend`; returns the program path (make is incremental)."""
    require_tools(backend)
    project = Path(project)
    proc = subprocess.run(["make", "-s", f"-j{jobs}", "-f", f"Makefile.{backend}"], cwd=project,
                          capture_output=True, text=True)
    log_dir = project / BUILD_DIRS[backend]
    log_dir.mkdir(exist_ok=True)
    (log_dir / "build.log").write_text(proc.stdout + proc.stderr)
    if proc.returncode != 0:
        raise BuildError(f"{project}: {backend} build failed: {_first_error(proc.stderr + proc.stdout)} "
                         f"(log: {log_dir / 'build.log'})")
    return log_dir / PROGRAMS[backend]


@dataclass
class RunResult:
    outputs: dict[str, np.ndarray]  # tensor name -> int64 [N, ...]
    perf: np.ndarray  # uint32 [N, n_layers, 3]: total, kernel, dma
    log: str  # the program's printed output


def write_frames(path: Path, images: np.ndarray) -> None:
    images = np.ascontiguousarray(images, dtype=np.uint8)
    n = images.shape[0]
    frame_bytes = int(np.prod(images.shape[1:]))
    path.write_bytes(FRAMES_MAGIC + struct.pack("<II", n, frame_bytes) + images.tobytes())


def parse_dump(data: bytes, graph: IntGraph, n_frames: int) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """dump.bin -> ({layer output tensor: int64 [N, ...]}, perf uint32 [N, L, 3])."""
    n_layers = len(graph.layers)
    header = len(DUMP_MAGIC) + 8
    if data[:8] != DUMP_MAGIC or struct.unpack("<II", data[8:header]) != (n_frames, n_layers):
        raise BuildError(f"dump.bin: bad header (expected {n_frames} frames x {n_layers} layers)")
    infos = [graph.tensor(layer.output) for layer in graph.layers]
    frame_bytes = sum(t.nbytes for t in infos) + 4 * len(PERF_FIELDS) * n_layers
    if len(data) != header + n_frames * frame_bytes:
        raise BuildError(f"dump.bin: {len(data)} bytes, expected {header + n_frames * frame_bytes}")
    dtypes = {"uint8": "<u1", "int8": "<i1", "int32": "<i4"}
    per_tensor: dict[str, list[np.ndarray]] = {t.name: [] for t in infos}
    perf = np.zeros((n_frames, n_layers, len(PERF_FIELDS)), np.uint32)
    pos = header
    for f in range(n_frames):
        for info in infos:
            values = np.frombuffer(data, dtypes[info.dtype], int(np.prod(info.shape)), pos)
            per_tensor[info.name].append(values.reshape(info.shape).astype(np.int64))
            pos += info.nbytes
        perf[f] = np.frombuffer(data, "<u4", n_layers * len(PERF_FIELDS), pos).reshape(n_layers, -1)
        pos += 4 * len(PERF_FIELDS) * n_layers
    return {name: np.stack(v) for name, v in per_tensor.items()}, perf


def run(project: Path, backend: str, graph: IntGraph, images: np.ndarray) -> RunResult:
    """Build if needed, run `images` through the program, return its dumps."""
    program = build(project, backend).resolve()
    images = np.asarray(images, dtype=np.uint8)
    with tempfile.TemporaryDirectory(prefix=f"d2d_{backend}_") as tmp:
        work = Path(tmp)
        write_frames(work / "frames.bin", images)
        cmd = [str(program)] if backend == "host" else [*QEMU_RV32, str(program)]
        env = dict(os.environ, ASAN_OPTIONS="detect_leaks=1:abort_on_error=0", UBSAN_OPTIONS="print_stacktrace=1")
        try:
            proc = subprocess.run(cmd, cwd=work, capture_output=True, text=True, stdin=subprocess.DEVNULL,
                                  timeout=RUN_TIMEOUT_S, env=env)
        except subprocess.TimeoutExpired:
            raise BuildError(f"{project}: {backend} run did not finish in {RUN_TIMEOUT_S} s") from None
        log = proc.stdout + proc.stderr
        if proc.returncode != 0:
            raise BuildError(f"{project}: {backend} run failed (exit {proc.returncode}){_where_it_stopped(work, graph)}: "
                             f"{_first_error(log)}")
        dump = (work / "dump.bin").read_bytes()
    outputs, perf = parse_dump(dump, graph, images.shape[0])
    return RunResult(outputs, perf, log)


def _where_it_stopped(work: Path, graph: IntGraph) -> str:
    """' in layer L (frame F)' from the partial dump.bin of a run that aborted, else ''."""
    path = work / "dump.bin"
    data = path.read_bytes() if path.is_file() else b""
    if data[:8] != DUMP_MAGIC or len(data) < 16:
        return ""
    pos, frame = 16, 0
    while True:
        for layer in graph.layers:
            pos += graph.tensor(layer.output).nbytes
            if pos > len(data):
                return f" in layer {layer.name} (frame {frame})"
        pos += 4 * len(PERF_FIELDS) * len(graph.layers)
        frame += 1


SECTION_GROUPS = (("text", (".text", ".init", ".fini")), ("rodata", (".rodata", ".srodata")),
                  ("data", (".data", ".sdata", ".tdata")), ("bss", (".bss", ".sbss", ".tbss", "COMMON")))


def _sysv_sizes(path: Path) -> dict[str, int]:
    out = subprocess.run(["riscv64-unknown-elf-size", "-A", str(path)], capture_output=True, text=True, check=True).stdout
    sizes = dict.fromkeys((key for key, _ in SECTION_GROUPS), 0)
    for line in out.splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[1].isdigit():
            for key, prefixes in SECTION_GROUPS:
                if parts[0].startswith(prefixes):
                    sizes[key] += int(parts[1])
    return sizes


def section_sizes(project: Path) -> dict[str, dict[str, int]]:
    """Bytes of .text/.rodata/.data/.bss of the rv32 build: "project" sums the project's own
    object files (kernels, runtime, network, weights, tile tables); "elf" is the linked program
    incl. picolibc, whose linker script folds .rodata into .text."""
    require_tools("rv32")
    build_dir = Path(project) / BUILD_DIRS["rv32"]
    total = dict.fromkeys((key for key, _ in SECTION_GROUPS), 0)
    for obj in sorted(build_dir.rglob("*.o")):
        for key, n in _sysv_sizes(obj).items():
            total[key] += n
    return {"project": total, "elf": _sysv_sizes(build_dir / PROGRAMS["rv32"])}
