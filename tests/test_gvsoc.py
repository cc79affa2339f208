"""Codegen, rung 6: the generated project bare metal on GVSoC gap8_revc (8 real cores, the
asynchronous cluster DMA, Xpulp through .insn) equals the numpy simulator on every layer.

Covering subset: the FCNN-like graph at the default target (49.7 KB L1, 8 cores, double
buffered) and at 8 KiB / 1 core / single buffered; twelve tests/random_graphs.py kinds at 8 KiB
(forced tiling) with 8 and 1 cores and double buffering alternating, one of them with
channel-split tiles; 2D transfers with an L2 stride over mchan's 15-bit field; the
3-channel x 4-pixel blocks of a last group of 3 channels in all four asm variants; the portable
kernels (XPULP=0) once. Faults injected into a generated
project (one weight byte; a DMA wait removed; every prefetch into slot 0, the one being
read; core stacks smaller than their use) must be caught. Needs GVSoC (`make gvsoc`); under CI=true a missing GVSoC fails.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import random_graphs as testing
from d2d_deploy import kernel_select
from d2d_deploy.codegen.layer_sources import layer_sources
from d2d_deploy.verify import gvsoc as verify_gvsoc
from d2d_deploy.errors import BuildError
from d2d_deploy.planner.measured import compare_measured, render_measured
from d2d_deploy.planner.plan import plan_network
from d2d_deploy.planner.report import build_report
from d2d_deploy.targets import load_target
from d2d_deploy.verify import verify_backend
from test_codegen_support import assert_exact, frames, make_project

L1_8K = 8 * 1024
HARNESS = Path(__file__).parent / "kernel_harness"
KINDS = ("conv3x3_s1", "conv3x3_s2", "conv5x5", "pointwise", "dwconv", "maxpool", "avgpool", "global_avgpool",
         "add", "linear", "int8_act", "decode", "padded_c8")


def _gvsoc_available() -> bool:
    try:
        verify_gvsoc.launcher()
    except BuildError:
        if os.environ.get("CI") == "true":
            raise
        return False
    return shutil.which("riscv64-unknown-elf-gcc") is not None


pytestmark = [pytest.mark.gvsoc, pytest.mark.skipif(not _gvsoc_available(), reason="GVSoC not built (make gvsoc)")]
_DONOR: list[Path] = []


def build_reusing_kernels(project: Path, xpulp: bool = True) -> None:
    """verify_gvsoc.build, with the kernel objects of the previous project (same sources, same
    flags) copied in first: make then compiles only the network-specific files."""
    if _DONOR and xpulp:
        donor = _DONOR[-1]
        same = all((donor / "runtime/src" / f.name).read_bytes() == f.read_bytes()
                   for f in (project / "runtime/src").iterdir())
        if same and (donor / "build-gvsoc/cflags").is_file():
            dst = project / "build-gvsoc"
            (dst / "runtime/src").mkdir(parents=True, exist_ok=True)
            shutil.copy(donor / "build-gvsoc/cflags", dst / "cflags")
            for obj in sorted((donor / "build-gvsoc/runtime/src").glob("*.o")):
                shutil.copy(obj, dst / "runtime/src" / obj.name)
    verify_gvsoc.build(project, xpulp=xpulp)
    if xpulp:
        _DONOR.append(project)


def run(project: Path, graph, images: np.ndarray, xpulp: bool = True, timeout_s: float | None = None):
    """(VerifyReport against the simulator, the backend's options with its measurements)."""
    build_reusing_kernels(project, xpulp)
    options = {"build": str(project), "xpulp": xpulp, "gvsoc_timeout_s": timeout_s}
    outputs = verify_gvsoc.run_gvsoc(graph, images, options)
    return verify_backend(graph, images, outputs), options


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("gvsoc")


@pytest.fixture(scope="module")
def fcnn():
    return testing.fcnn_like_graph(seed=4)


def test_gvsoc_fcnn_default(workdir, fcnn):
    project = make_project(workdir / "fcnn_default", fcnn)
    report, options = run(project, fcnn, frames(fcnn, 2, seed=2))
    assert_exact(report)
    s = options["backend_data"]["gvsoc"]
    assert s["label"] == "GVSoC gap8_revc" and s["frames"] == 2
    for e in s["layers"]:
        assert e["cycles"] > 0 and e["fork_cycles"] <= e["cycles"], e
        if e["op"] == "conv":  # every conv layer is split over the 8 cores, and each does work
            assert e["cores_used"] == 8 and e["core_instr_min"] > 0, e
        assert e["cycles"] >= e["core_cycles_max"], e  # core 0 times the layer: not less than any core's share
    assert s["cycles_per_frame"] == pytest.approx(sum(e["cycles"] for e in s["layers"]))
    assert s["fps"] == pytest.approx(175e6 / s["cycles_per_frame"])
    # Regression guard, not a goal: this graph and these frames measured 933,981.5 cycles per
    # frame (GVSoC is deterministic for one build; where the code lands in the icache moves a
    # frame by up to ~2 %). A change beyond 3 % is a change to look at and re-pin.
    assert s["cycles_per_frame"] == pytest.approx(933_981.5, rel=0.03), s["cycles_per_frame"]
    stacks = load_target("gap8")["l1"]["core_stack_bytes"]  # inside the target's core stacks
    assert all(0 < b < size for b, size in zip(s["stack_bytes_used"], stacks, strict=True)), s["stack_bytes_used"]
    # report --measured pairs the same layers: estimate vs GVSoC, ratio = measured / estimate
    plan = plan_network(fcnn, load_target("gap8"))
    cmp = compare_measured(build_report(fcnn, plan), s)
    assert [r["name"] for r in cmp["layers"]] == [layer.name for layer in fcnn.layers]
    for r, e in zip(cmp["layers"], s["layers"]):
        assert r["measured_cycles"] == e["cycles"] and r["ratio"] == pytest.approx(e["cycles"] / r["est_cycles"])
    assert "GVSoC gap8_revc" in render_measured(cmp) and "ESTIMATE" in render_measured(cmp)


def test_gvsoc_fcnn_8k_1core_single(workdir, fcnn):
    project = make_project(workdir / "fcnn_1core", fcnn, {"l1": L1_8K, "cores": 1, "double_buffer": False})
    report, options = run(project, fcnn, frames(fcnn, 1, seed=3))
    assert_exact(report)
    assert all(e["cores_used"] == 1 for e in options["backend_data"]["gvsoc"]["layers"])


def test_gvsoc_2d_dma_with_an_l2_stride_over_15_bits(workdir):
    """A 3x3 conv on rows of 1040 x 32 = 33,280 B, tiled in W at 8 KiB: every input copy is a
    2D transfer whose L2 stride exceeds mchan's 15-bit stride field; the gvsoc backend pushes
    its rows as 1D commands on one counter, and the output must stay exact."""
    b = testing.GraphBuilder("wide_rows", (3, 1040, 32), 7)
    graph = b.build([b.conv("conv", b.input, 8)], {"input_scale": 1.0 / 255.0, "source": "tests/test_gvsoc.py"})
    overrides = {"l1": L1_8K, "cores": 8, "double_buffer": True}
    (src,) = layer_sources(graph, plan_network(graph, load_target("gap8", overrides)))
    assert len(src.tiles) > 1 and all(t.xin.count > 1 and 32767 < t.xin.stride <= 65535 for t in src.tiles)
    project = make_project(workdir / "wide_rows", graph, overrides)
    report, _ = run(project, graph, frames(graph, 2, seed=11))
    assert_exact(report)


def test_gvsoc_conv_4x4_blocks_every_variant(workdir):
    """The general conv's 4-channel x 4-pixel asm blocks (in_c and out_c multiples of 4) in all
    four variants (uint8 / int8 input x clamp at 0 / below 0), 1 to 3 channel groups split over
    8 cores mid-block, interior rows with tails of 0..3 pixels, a 1x1 window (one window row),
    at the default L1 and at 8 KiB (more, narrower tiles)."""
    b = testing.GraphBuilder("conv4x4_variants", (19, 31, 4), seed=7)
    x = b.conv("c1", b.input, 8, dtype="int8", relu=False)  # uint8 in, clamp [-128, 127]
    x = b.conv("c2", x, 12, dtype="int8", relu=False)       # int8 in, clamp [-128, 127]
    x = b.conv("c3", x, 8, stride=(2, 2))                   # int8 in, clamp [0, 255]
    x = b.conv("c4", x, 8, hi=150)                          # uint8 in, clamp [0, 150]
    x = b.conv("c5", x, 4, kernel=(1, 1), dtype="int8", relu=False)
    graph = b.build([x], {"input_scale": 1.0 / 255.0, "source": "tests/test_gvsoc.py"})
    for name, overrides in (("conv4x4_default", {}), ("conv4x4_8k", {"l1": L1_8K, "cores": 8, "double_buffer": True})):
        project = make_project(workdir / name, graph, overrides)
        report, _ = run(project, graph, frames(graph, 2, seed=5))
        assert_exact(report)


def test_gvsoc_single_channel_conv_variants(workdir):
    """conv1's Xpulp loops in their other variants (the FCNN runs uint8 in, [0, hi] out): uint8
    in with a signed clamp, int8 in with a signed clamp, int8 in with [0, 200] and 20 channels
    (two record chunks); 45 columns (row tails, a last odd pixel), 8 KiB tiles (passes that
    leave the row), 8 cores (3-row groups and rows alone)."""
    b = testing.GraphBuilder("c1_variants", (19, 45, 1), 21)
    signed = b.conv("c1_u8_s8out", b.input, 1, dtype="int8", relu=False)
    signed = b.conv("c1_s8_s8out", signed, 1, dtype="int8", relu=False)
    graph = b.build([b.conv("c1_s8_u8out", signed, 20, hi=200)], {"input_scale": 1.0 / 255.0,
                                                                   "source": "tests/test_gvsoc.py"})
    assert [kernel_select.kernel_function(layer.op, tuple(layer.kernel), 1, [graph.tensor(layer.inputs[0]).dtype])
            for layer in graph.layers] == ["d2d_conv2d_c1_u8_s8", "d2d_conv2d_c1_s8_s8", "d2d_conv2d_c1_s8_s8"]
    project = make_project(workdir / "c1_variants", graph, {"l1": L1_8K, "cores": 8})
    report, _ = run(project, graph, frames(graph, 2, seed=13))
    assert_exact(report)


def kind_overrides(i: int, kind: str) -> dict:
    """Target overrides of kind i: 8 KiB of L1, 8 or 1 cores, double buffering on or off; the
    dwconv kind at 6 KiB, double-buffered, where the planner splits dw1's channels."""
    if kind == "dwconv":
        return {"l1": 6 * 1024, "cores": 8, "double_buffer": True}
    return {"l1": L1_8K, "cores": (8, 1)[i % 2], "double_buffer": i % 3 != 1}


@pytest.mark.parametrize("i,kind", list(enumerate(KINDS)), ids=list(KINDS))
def test_gvsoc_testing_kinds(workdir, i, kind):
    graph = testing.random_graph(kind, seed=100 + i)
    overrides = kind_overrides(i, kind)
    project = make_project(workdir / f"kind_{kind}", graph, overrides)
    report, _ = run(project, graph, frames(graph, 2, seed=i))
    assert_exact(report)


def test_gvsoc_kinds_cover_channel_split_and_tiling():
    """The kinds above, as planned there, include channel-split and multi-tile layers (so the
    2D DMA, slot alternation and weight reloads all ran)."""
    split = tiled = False
    for i, kind in enumerate(KINDS):
        graph = testing.random_graph(kind, seed=100 + i)
        plan = plan_network(graph, load_target("gap8", kind_overrides(i, kind)))
        for lp, layer in zip(plan.layers, graph.layers):
            tiled |= len(lp.tiles) > 1
            if layer.op in ("conv", "dwconv"):
                split |= any(t.out_c[1] - t.out_c[0] < graph.out_shape(layer)[2] for t in lp.tiles)
    assert split and tiled


def test_gvsoc_conv_last_group_of_3_every_variant(workdir):
    """The 3-channel x 4-pixel asm blocks of a last group of 3 channels (out_c % 4 == 3, the FCNN
    head's case) in all four variants (uint8 / int8 input x clamp at 0 / below 0), alone (3
    channels) and after full groups (7, 11), pointwise and 3x3 with padding, at the default L1
    and at 8 KiB (more tiles, split channels)."""
    b = testing.GraphBuilder("tail3_variants", (13, 22, 8), seed=11)
    mid = b.conv("mid", b.input, 8, dtype="int8", relu=False)
    t1 = b.conv("t1", b.input, 3, kernel=(1, 1), dtype="int8", relu=False)  # uint8 in, clamp [-128, 127]
    t2 = b.conv("t2", b.input, 7, hi=150)                                   # uint8 in, clamp [0, 150]
    t3 = b.conv("t3", mid, 11, kernel=(1, 1), dtype="int8", relu=False)     # int8 in, clamp [-128, 127]
    t4 = b.conv("t4", mid, 3)                                               # int8 in, clamp [0, 255]
    graph = b.build([t1, t2, t3, t4], {"input_scale": 1.0 / 255.0, "source": "tests/test_gvsoc.py"})
    for name, overrides in (("tail3_default", {}), ("tail3_8k", {"l1": L1_8K, "cores": 8, "double_buffer": True})):
        project = make_project(workdir / name, graph, overrides)
        report, _ = run(project, graph, frames(graph, 2, seed=6))
        assert_exact(report)


def test_gvsoc_portable_kernels(workdir):
    graph = testing.random_graph("conv3x3_s1", seed=100)
    project = make_project(workdir / "portable", graph, {"l1": L1_8K, "cores": 1})
    report, _ = run(project, graph, frames(graph, 2, seed=5), xpulp=False)
    assert_exact(report)


# ---- faults injected into a generated project: the gvsoc rung must catch each ------------

@pytest.fixture(scope="module")
def fault_base(workdir):
    graph = testing.random_graph("conv3x3_s1", seed=100)
    project = make_project(workdir / "fault_base", graph, {"l1": L1_8K, "cores": 8, "double_buffer": True})
    report, _ = run(project, graph, frames(graph, 2, seed=9))
    assert_exact(report)  # the unmodified project passes
    return graph, project


def _mutated(fault_base, workdir, name: str, file: str, edit) -> tuple:
    graph, base = fault_base
    project = workdir / f"fault_{name}"
    shutil.copytree(base, project)
    path = project / file
    text = path.read_text()
    new = edit(text)
    assert new != text, f"fault {name}: the edit did not apply"
    path.write_text(new)
    return graph, project


def _caught(graph, project) -> str:
    try:  # the intact program takes ~2 s of GVSoC: 30 s is a hang
        report, _ = run(project, graph, frames(graph, 2, seed=9), timeout_s=30)
    except BuildError as exc:
        return str(exc)
    assert not report.ok, "the fault was not caught"
    return report.mismatch_line()


def test_gvsoc_catches_a_changed_weight_byte(fault_base, workdir):
    def flip(text):  # the first weight value of the first layer file: +1 (or -1 at 127)
        m = re.search(r"(d2d_w_\w+\[\d+\][^{]*\{\s*)(-?\d+)", text)
        v = int(m.group(2))
        return text[:m.start(2)] + str(v - 1 if v == 127 else v + 1) + text[m.end(2):]
    weights = next(p.name for p in sorted(fault_base[1].glob("*.c")) if re.search(r"d2d_w_\w+\[\d+\]", p.read_text()))
    graph, project = _mutated(fault_base, workdir, "weight", weights, flip)
    assert "first mismatch" in _caught(graph, project)


def test_gvsoc_catches_a_removed_load_wait(fault_base, workdir):
    # the gvsoc backend starts a tile's transfers only at the kernel's d2d_dma_kick (or a
    # wait): without the wait the first tile computes from L1 bytes never loaded
    graph, project = _mutated(fault_base, workdir, "wait", "d2d_exec.c",
                              lambda t: t.replace("wait_all(&ring, &load_jobs[set]);", ""))
    assert "first mismatch" in _caught(graph, project)


def test_gvsoc_catches_a_prefetch_into_the_slot_being_read(fault_base, workdir):
    graph, project = _mutated(fault_base, workdir, "slot", "d2d_exec.c",
                              lambda t: t.replace("L->l1.x0[in_slot]", "L->l1.x0[0]"))
    assert "first mismatch" in _caught(graph, project)


def test_gvsoc_catches_a_core_stack_too_small(fault_base, workdir):
    # the other cores' stacks 16 B smaller than the deepest use measured on them: the run must
    # fail naming the core, not pass on a stack that ran into the next core's
    graph, base = fault_base
    options = {"build": str(base)}  # built by the fixture
    verify_gvsoc.run_gvsoc(graph, frames(graph, 2, seed=9), options)
    need = max(options["backend_data"]["gvsoc"]["stack_bytes_used"][1:])
    graph, project = _mutated(fault_base, workdir, "stack", "Makefile.gvsoc",
                              lambda t: re.sub(r"-DD2D_STACK=\d+", f"-DD2D_STACK={need - 16}", t))
    message = _caught(graph, project)
    assert re.search(r"core [1-7] used all \d+ B of its stack", message), message


# ---- the runtime alone: barrier, 2D DMA, more jobs than DMA counters, misuse -------------

def _runtime_program(fault_base, workdir, mode: int) -> subprocess.CompletedProcess:
    """tests/kernel_harness/gvsoc_runtime_test.c built with the fault project's Makefile.gvsoc
    (its flags and L1 layout: 8 cores) in place of the network, run on GVSoC."""
    _, base = fault_base
    project = workdir / f"runtime_{mode}"
    if not project.exists():
        shutil.copytree(base, project)
    src = project / f"runtime_test_{mode}.c"
    src.write_text(f"#define D2D_TEST_MODE {mode}\n" + (HARNESS / "gvsoc_runtime_test.c").read_text())
    backend = sorted(str(p.relative_to(project)) for p in (project / "runtime/backends/gvsoc").iterdir()
                     if p.suffix in (".c", ".S"))
    subprocess.run(["make", "-s", "-f", "Makefile.gvsoc", f"BUILD=build-rt{mode}", f"SRCS={src.name} {' '.join(backend)}"],
                   cwd=project, check=True, capture_output=True)
    elf = project / f"build-rt{mode}" / "prog.elf"
    return subprocess.run([str(verify_gvsoc.launcher()), f"--work-dir={project / 'gvsoc'}", "run", "--image", "--flash",
                           "--exec", f"--binary={elf}"], capture_output=True, text=True, timeout=120)


def test_gvsoc_runtime_barrier_dma_counters(fault_base, workdir):
    proc = _runtime_program(fault_base, workdir, 1)
    assert proc.returncode == 0 and "gvsoc runtime ok" in proc.stdout, proc.stdout[-2000:]


@pytest.mark.parametrize("mode,message", [(2, "issued again before its d2d_dma_wait"), (3, "was not issued")])
def test_gvsoc_runtime_stops_misuse(fault_base, workdir, mode, message):
    proc = _runtime_program(fault_base, workdir, mode)
    assert proc.returncode == 3 and message in proc.stdout, proc.stdout[-2000:]
