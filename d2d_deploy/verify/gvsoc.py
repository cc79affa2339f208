"""The `gvsoc` verify backend: the generated project, bare metal, on GVSoC gap8_revc.

Registered into d2d_deploy.verify's BACKENDS at import. It builds the project's
Makefile.gvsoc (Debian's riscv64-unknown-elf-gcc; runtime/backends/gvsoc: FC boot, cluster
power-up, 8 cores, the real asynchronous cluster DMA, Xpulp kernels through .insn), puts the
frames into the ELF's .d2d_frames section (objcopy --update-section, no relink), runs it on
GreenWaves' GVSoC model of the GAP8 (gapy, built once by `make gvsoc`) and parses what the
harness (d2d_deploy/templates/c/verify_gvsoc.c) prints: every layer's output bytes and its counters.

Measured per layer (all "GVSoC gap8_revc": a model of the chip, not silicon): cluster cycles
of core 0 over the layer (its forks end when the slowest core ends, so this is the layer's
wall time in cluster cycles), the cycles of the forked compute, the cycles core 0 waited in
d2d_dma_wait, per core instructions and load stalls (min/max over the cores that worked),
MAC/cycle; per frame cycles and fps at the target's cluster clock. They accumulate over the
launches of one verify run in options["backend_data"]["gvsoc"] and options["backend_report"].
"""
from __future__ import annotations

import os
import shutil
import signal
import struct
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from d2d_deploy.codegen import build as cbuild
from d2d_deploy.errors import BuildError, D2DError
from d2d_deploy.ir import IntGraph, layer_macs
from d2d_deploy.verify import register_backend

LABEL = "GVSoC gap8_revc"
GVSOC_VERSION = "a230265"  # the GAP SDK snapshot tools/build_gvsoc.sh builds (same cache path)
TOOLS = ("riscv64-unknown-elf-gcc", "riscv64-unknown-elf-objcopy", "riscv64-unknown-elf-size", "make")
BUILD_DIR, PROGRAM = "build-gvsoc", "prog.elf"
FRAMES_SECTION = ".d2d_frames"
RUN_TIMEOUT_S = 120  # per launch, plus RUN_TIMEOUT_PER_FRAME_S per frame (the FCNN takes ~5 s a frame)
RUN_TIMEOUT_PER_FRAME_S = 60
PERF_CORE_FIELDS = ("cycles", "instr", "ld_stall")


def launcher() -> Path:
    """The gapy launcher tools/build_gvsoc.sh wrote (D2D_GVSOC_RUN overrides the path)."""
    if os.environ.get("D2D_GVSOC_RUN"):
        path = Path(os.environ["D2D_GVSOC_RUN"])
    else:
        cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "d2d-deploy"
        name = "gvsoc-user-sdk" if os.environ.get("GAP_SDK_HOME") else f"gvsoc-{GVSOC_VERSION}"
        path = cache / name / "bin" / "gvsoc-run"
    if not path.is_file():
        raise BuildError(f"GVSoC not built ({path} missing); run `make gvsoc` (builds it from "
                         "../shared/third_party/gap_sdk, or uses $GAP_SDK_HOME)")
    return path


def build(project: Path, xpulp: bool = True) -> Path:
    for tool in TOOLS:
        if shutil.which(tool) is None:
            raise BuildError(f"{tool} not found (needed by the gvsoc backend); run `make setup` to install it")
    proc = subprocess.run(["make", "-s", "-j2", "-f", "Makefile.gvsoc", f"XPULP={int(xpulp)}"], cwd=project,
                          capture_output=True, text=True)
    log_dir = project / BUILD_DIR
    log_dir.mkdir(exist_ok=True)
    (log_dir / "build.log").write_text(proc.stdout + proc.stderr)
    if proc.returncode != 0:
        first = next((ln.strip() for ln in (proc.stderr + proc.stdout).splitlines()
                      if any(m in ln for m in cbuild.ERROR_MARKERS)), (proc.stderr or proc.stdout).strip()[-300:])
        raise BuildError(f"{project}: gvsoc build failed: {first} (log: {log_dir / 'build.log'})")
    return log_dir / PROGRAM


def frames_capacity(elf: Path) -> int:
    """Bytes of the ELF's .d2d_frames section."""
    out = subprocess.run(["riscv64-unknown-elf-size", "-A", str(elf)], capture_output=True, text=True, check=True).stdout
    for line in out.splitlines():
        parts = line.split()
        if parts and parts[0] == FRAMES_SECTION:
            return int(parts[1])
    raise BuildError(f"{elf}: no {FRAMES_SECTION} section (not built from Makefile.gvsoc)")


def run_elf(elf: Path, images: np.ndarray, work: Path, max_output_bytes: int, timeout_s: float | None = None) -> str:
    """One GVSoC launch on `images` (they must fit the frames section); returns its output.
    A program that prints more than max_output_bytes or runs past the time limit is stopped
    (a runaway program is an error, not a hang); timeout_s overrides the default limit."""
    images = np.ascontiguousarray(images, dtype=np.uint8)
    blob = cbuild.FRAMES_MAGIC + struct.pack("<II", images.shape[0], int(np.prod(images.shape[1:]))) + images.tobytes()
    room = frames_capacity(elf)
    if len(blob) > room:
        raise BuildError(f"{elf}: {images.shape[0]} frame(s) need {len(blob)} B, {FRAMES_SECTION} has {room} B")
    (work / "frames.bin").write_bytes(blob + bytes(room - len(blob)))
    run = work / "run.elf"
    subprocess.run(["riscv64-unknown-elf-objcopy", f"--update-section={FRAMES_SECTION}={work / 'frames.bin'}",
                    str(elf), str(run)], check=True, capture_output=True)
    cmd = [str(launcher()), f"--work-dir={work / 'gvsoc'}", "run", "--image", "--flash", "--exec", f"--binary={run}"]
    timeout = timeout_s or RUN_TIMEOUT_S + RUN_TIMEOUT_PER_FRAME_S * images.shape[0]
    out_path = work / "gvsoc.log"
    with open(out_path, "wb") as out:
        proc = subprocess.Popen(cmd, cwd=work, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                start_new_session=True)
        start, why = time.monotonic(), None
        while proc.poll() is None:
            time.sleep(0.2)
            if out_path.stat().st_size > max_output_bytes:
                why = f"printed more than {max_output_bytes:,} B (a runaway program)"
            elif time.monotonic() - start > timeout:
                why = f"did not finish in {timeout} s"
            if why:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
                raise BuildError(f"{elf}: GVSoC run {why}")
    log = out_path.read_text(errors="replace")
    if proc.returncode != 0:
        first = next((ln.strip() for ln in log.splitlines() if "error" in ln.lower()), log.strip()[-300:] or "(no output)")
        raise BuildError(f"{elf}: GVSoC run failed (exit {proc.returncode}): {first[:300]}")
    return log


def expected_output_bytes(graph: IntGraph, n_frames: int, n_cores: int) -> int:
    """An upper bound of what the harness prints for n_frames (hex dumps, counter lines)."""
    dump = sum(2 * graph.tensor(layer.output).nbytes + 64 + 12 * (4 + 3 * n_cores) for layer in graph.layers)
    return n_frames * dump + 64 * n_cores + 4096


def parse_output(log: str, graph: IntGraph, n_frames: int, n_cores: int) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, list[int]]:
    """The harness's lines -> (outputs {tensor: int64 [N, ...]}, layer perf uint32 [N, L, 4]
    (total, kernel, dma wait, forced waits), core perf uint32 [N, L, cores, 3], stack bytes)."""
    n_layers = len(graph.layers)
    infos = [graph.tensor(layer.output) for layer in graph.layers]
    dtypes = {"uint8": np.uint8, "int8": np.int8, "int32": "<i4"}
    outputs: dict[str, list[np.ndarray]] = {t.name: [] for t in infos}
    perf = np.zeros((n_frames, n_layers, 4), np.uint32)
    cores = np.zeros((n_frames, n_layers, n_cores, len(PERF_CORE_FIELDS)), np.uint32)
    stacks: list[int] = []
    n_out = n_perf = 0
    done = None
    for line in log.splitlines():
        at = line.find("D2D ")
        if at < 0:
            continue
        fields = line[at:].split()
        if fields[1] == "L":
            layer = int(fields[2])
            frame, expect = divmod(n_out, n_layers)
            if layer != expect or frame >= n_frames:
                raise BuildError(f"GVSoC output: layer {layer} out of order (expected frame {frame}, layer {expect})")
            info = infos[layer]
            data = bytes.fromhex(fields[3]) if len(fields) > 3 else b""
            if len(data) != info.nbytes:
                raise BuildError(f"GVSoC output: layer {graph.layers[layer].name} frame {frame}: {len(data)} B, "
                                 f"expected {info.nbytes}")
            outputs[info.name].append(np.frombuffer(data, dtypes[info.dtype]).reshape(info.shape).astype(np.int64))
            n_out += 1
        elif fields[1] == "P":
            frame, layer = divmod(n_perf, n_layers)
            values = [int(v) for v in fields[3:]]
            if int(fields[2]) != layer or len(values) != 4 + 3 * n_cores:
                raise BuildError(f"GVSoC output: bad counter line {line[at:at + 80]!r}")
            perf[frame, layer] = values[:4]
            cores[frame, layer] = np.array(values[4:]).reshape(n_cores, 3)
            n_perf += 1
        elif fields[1] == "S":
            core, used, size = int(fields[2]), int(fields[3]), int(fields[4])
            if used >= size:  # its last word written: the stack may have run into the next one
                raise BuildError(f"GVSoC run: core {core} used all {size:,} B of its stack (the target's "
                                 f"l1.core_stack_bytes[{core}]); it may have overflowed: give it more")
            stacks.append(used)
        elif fields[1] == "END":
            done = int(fields[2])
    if done != n_frames or n_out != n_frames * n_layers or n_perf != n_frames * n_layers:
        tail = "\n".join(log.strip().splitlines()[-3:])
        raise BuildError(f"GVSoC output incomplete ({n_out} of {n_frames * n_layers} layer dumps): {tail}")
    return {name: np.stack(v) for name, v in outputs.items()}, perf, cores, stacks


def cluster_mhz(manifest: dict) -> float:
    from d2d_deploy.targets import load_target

    t = manifest["target"]
    target = load_target(t["name"], {"op_point": t.get("op_point")})
    return float(target["op_points"][target["op_point"]]["cluster_mhz"])


def perf_summary(graph: IntGraph, perf: np.ndarray, cores: np.ndarray, stacks: list[int], mhz: float) -> dict:
    """Per-layer and per-frame figures (means over the frames), JSON-able."""
    layers = []
    mean = perf.astype(np.float64).mean(axis=0)
    core_mean = cores.astype(np.float64).mean(axis=0)  # [L, cores, 3]
    for i, layer in enumerate(graph.layers):
        total, kernel, dma, forced = (float(v) for v in mean[i])
        worked = core_mean[i][core_mean[i][:, 0] > 0]
        macs = layer_macs(graph, layer)
        entry = {"name": layer.name, "op": layer.op, "macs": macs, "cycles": total, "fork_cycles": kernel,
                 "dma_wait_cycles": dma, "dma_forced_waits": forced, "cores_used": int(worked.shape[0]),
                 "mac_per_cycle": macs / total if total else None}
        for k, field in enumerate(PERF_CORE_FIELDS):
            col = worked[:, k] if worked.size else np.zeros(1)
            entry[f"core_{field}_min"], entry[f"core_{field}_max"] = float(col.min()), float(col.max())
        layers.append(entry)
    cycles = sum(e["cycles"] for e in layers)
    macs = sum(e["macs"] for e in layers)
    return {"label": LABEL, "frames": int(perf.shape[0]), "cluster_mhz": mhz, "layers": layers,
            "cycles_per_frame": cycles, "dma_wait_cycles_per_frame": sum(e["dma_wait_cycles"] for e in layers),
            "macs_per_frame": macs, "mac_per_cycle": macs / cycles if cycles else None,
            "fps": mhz * 1e6 / cycles if cycles else None, "stack_bytes_used": stacks}


def render_perf(s: dict) -> list[str]:
    lines = [f"{s['label']} (a model of the chip, not silicon), mean of {s['frames']} frame(s), cluster cycles:",
             f"{'layer':<14}{'MAC':>11}{'cycles':>11}{'MAC/cyc':>9}{'fork':>11}{'DMA wait':>10}{'cores':>6}"
             f"{'instr/core min..max':>22}{'ld stall min..max':>20}"]
    for e in s["layers"]:
        mpc = f"{e['mac_per_cycle']:.2f}" if e["mac_per_cycle"] else "-"
        lines.append(f"{e['name']:<14}{e['macs']:>11,}{e['cycles']:>11,.0f}{mpc:>9}{e['fork_cycles']:>11,.0f}"
                     f"{e['dma_wait_cycles']:>10,.0f}{e['cores_used']:>6}"
                     f"{e['core_instr_min']:>11,.0f}..{e['core_instr_max']:<9,.0f}"
                     f"{e['core_ld_stall_min']:>9,.0f}..{e['core_ld_stall_max']:<9,.0f}")
    lines.append(f"frame: {s['cycles_per_frame']:,.0f} cycles ({s['label']}), {s['mac_per_cycle']:.2f} MAC/cycle, "
                 f"DMA wait {s['dma_wait_cycles_per_frame']:,.0f} cycles, {s['fps']:.1f} fps at "
                 f"{s['cluster_mhz']:g} MHz cluster clock")
    if s["stack_bytes_used"]:
        lines.append("stack used per core (B): " + " ".join(str(b) for b in s["stack_bytes_used"]))
    return lines


def run_gvsoc(graph: IntGraph, images: np.ndarray, options: dict) -> dict[str, np.ndarray]:
    project = options.get("build")
    if not project:
        raise D2DError("the gvsoc backend needs --build DIR (a project written by `d2d-deploy codegen`)")
    project = Path(project)
    manifest = cbuild.check_project(project, graph)
    if not (project / "Makefile.gvsoc").is_file():
        raise D2DError(f"{project}: no Makefile.gvsoc (generated by an older d2d-deploy); re-run `d2d-deploy codegen`")
    if "l3" in manifest:  # the bare-metal backend has no HyperRAM driver (d2d_runtime.h)
        raise D2DError(f"{project}: streams params from L3 ({', '.join(manifest['l3']['streamed_layers'])}); the gvsoc "
                       "backend has no L3 (HyperRAM) support: verify it with --backend host or rv32")
    elf = build(project, xpulp=options.get("xpulp", True)).resolve()  # xpulp False: the portable kernels
    n_cores = int(manifest["target"]["cores"])
    per_launch = max(1, (frames_capacity(elf) - 16) // int(np.prod(images.shape[1:])))
    results, perfs, core_perfs, stacks = [], [], [], []
    with tempfile.TemporaryDirectory(prefix="d2d_gvsoc_") as tmp:
        for start in range(0, images.shape[0], per_launch):
            chunk = images[start:start + per_launch]
            log = run_elf(elf, chunk, Path(tmp), 2 * expected_output_bytes(graph, chunk.shape[0], n_cores),
                          options.get("gvsoc_timeout_s"))
            out, perf, cores, stacks = parse_output(log, graph, chunk.shape[0], n_cores)
            results.append(out)
            perfs.append(perf)
            core_perfs.append(cores)
    runs = options.setdefault("_gvsoc_perf", ([], []))
    runs[0].extend(perfs)
    runs[1].extend(core_perfs)
    summary = perf_summary(graph, np.concatenate(runs[0]), np.concatenate(runs[1]), stacks, cluster_mhz(manifest))
    options["backend_data"] = {"gvsoc": summary}
    options["backend_report"] = render_perf(summary)
    return {name: np.concatenate([r[name] for r in results]) for name in results[0]}


register_backend("gvsoc", run_gvsoc)
