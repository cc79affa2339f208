"""Codegen, rung 4 (host C under ASan+UBSan == the numpy simulator on every layer) and the
project's properties: byte-identical regeneration, atomic writes, plan checks, the DMA
descriptors' meaning, warnings as errors, a patched weight caught with exit 1, missing tools.

Expected values come from d2d_deploy.sim (numpy, independent of the C) or, for the DMA
descriptors, from plain numpy slicing written here.
"""
from __future__ import annotations

import dataclasses
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import random_graphs as testing
from d2d_deploy.codegen import build as cbuild
from d2d_deploy.codegen.emit import generate
from d2d_deploy.codegen.layer_sources import layer_sources
from d2d_deploy.codegen.project import write_project
from d2d_deploy.errors import BuildError, D2DError
from d2d_deploy.onnx_io import read_onnx, write_onnx
from d2d_deploy.planner.plan import plan_network
from d2d_deploy.sim import simulate
from d2d_deploy.targets import load_target
from d2d_deploy.verify import load_frames
from rungs import host_tools  # noqa: F401 (a fixture)
from test_codegen_support import (assert_exact, build_shared, frames, make_project, quantized_test_network,
                                  run_and_compare, zoo_names)

needs_gcc = pytest.mark.usefixtures("host_tools")
L1_8K = 8 * 1024


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("codegen")


@pytest.fixture(scope="module")
def fcnn_onnx(workdir) -> Path:
    path = workdir / "fcnn.q.onnx"
    write_onnx(testing.fcnn_like_graph(seed=3), path)
    return path


@pytest.fixture(scope="module")
def fcnn(fcnn_onnx):
    return read_onnx(fcnn_onnx)  # what `d2d-deploy codegen` / `verify` read


@pytest.fixture(scope="module")
def fcnn_default_project(workdir, fcnn) -> Path:
    project = make_project(workdir / "fcnn_default", fcnn)
    build_shared(project, "host")
    return project


def _cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "d2d_deploy", *args], capture_output=True, text=True, cwd=cwd)


def _tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


# ---- rung 4: host C == simulator ---------------------------------------------------------

@needs_gcc
def test_host_fcnn_default_32_frames(fcnn_default_project, fcnn):
    report, _ = run_and_compare(fcnn_default_project, "host", fcnn, frames(fcnn, 32))
    assert_exact(report)
    assert report.frames == 32


@needs_gcc
def test_padded_convs_land_their_input_padded(workdir, fcnn_default_project, fcnn):
    # The 3x3 convs with padding and C_in % 4 == 0 (conv2-conv4 of the FCNN; conv1 has C_in 1)
    # have a padded tile's input landed with room for its padding (kernel_select.pads_input) ...
    wanted = {layer.name for layer in fcnn.layers if layer.op == "conv" and tuple(layer.kernel) != (1, 1)
              and fcnn.in_shape(layer)[2] % 4 == 0 and any(layer.pad)}
    assert wanted == {"conv2", "conv3", "conv4"}
    padded = {re.search(r"layer '([^']+)'", p.read_text()).group(1) for p in fcnn_default_project.glob("layer_*.c")
              if ".lands_padded = 1," in p.read_text() and "d2d_call_padded_conv2d_" in p.read_text()}
    assert padded == wanted
    # ... whose padding a fork of its own zeroes: without it (the input still landed padded)
    # conv2 reads its neighbours' pixels (the landing's 2D load reads them into the padding)
    # and the DMA's poison
    project = workdir / "fcnn_no_zeroing"
    shutil.copytree(fcnn_default_project, project)
    exec_c = project / "d2d_exec.c"
    zeroing = "d2d_team_fork(L->n_cores, d2d_call_zero_pad, &call);"
    assert exec_c.read_text().count(zeroing) == 1
    exec_c.write_text(exec_c.read_text().replace(zeroing, "{}"))
    report, _ = run_and_compare(project, "host", fcnn, frames(fcnn, 2))
    assert not report.ok and report.first_bad.layer == "conv2", "\n".join(report.render())


FCNN_SMALL_L1 = [
    pytest.param({"l1": L1_8K, "cores": 2, "double_buffer": False}, id="8KiB-2cores-single"),
    pytest.param({"l1": L1_8K, "cores": 1, "double_buffer": True}, id="8KiB-1core-double"),
    pytest.param({"l1": L1_8K, "cores": 8, "double_buffer": False}, id="8KiB-8cores-single"),
]


@needs_gcc
@pytest.mark.parametrize("overrides", FCNN_SMALL_L1)
def test_host_fcnn_small_l1(workdir, fcnn, overrides):
    project = make_project(workdir / f"fcnn_{overrides['cores']}_{overrides['double_buffer']}", fcnn, overrides)
    plan = plan_network(fcnn, load_target("gap8", overrides))
    assert all(len(lp.tiles) > 1 for lp in plan.layers[:5])  # the budget forces tiling
    report, _ = run_and_compare(project, "host", fcnn, frames(fcnn, 3, seed=1))
    assert_exact(report)


def _kind_overrides(i: int) -> dict:
    """Covering cycle over the testing kinds: cores 1/2/8 x double buffering on/off, 8 KiB L1."""
    return {"l1": L1_8K, "cores": (1, 2, 8)[i % 3], "double_buffer": i % 2 == 0}


@needs_gcc
@pytest.mark.parametrize("i,kind", list(enumerate(testing.KINDS)), ids=list(testing.KINDS))
def test_host_testing_kinds(workdir, i, kind):
    graph = testing.random_graph(kind, seed=i)
    project = make_project(workdir / f"kind_{kind}", graph, _kind_overrides(i))
    report, _ = run_and_compare(project, "host", graph, frames(graph, 4, seed=i))
    assert_exact(report)


@needs_gcc
@pytest.mark.parametrize("name", zoo_names())
def test_host_test_networks(workdir, name):
    graph = quantized_test_network(name)
    overrides = {"l1": L1_8K, "cores": 8, "double_buffer": True}
    project = make_project(workdir / f"net_{name}", graph, overrides)
    report, _ = run_and_compare(project, "host", graph, frames(graph, 3, seed=5))
    assert_exact(report)


# ---- project properties ------------------------------------------------------------------

def test_byte_identical_regeneration(fcnn):
    plan = plan_network(fcnn, load_target("gap8", {"l1": L1_8K}))
    first, second = generate(fcnn, plan), generate(fcnn, plan_network(fcnn, load_target("gap8", {"l1": L1_8K})))
    assert first == second
    text = b"".join(first.values())
    assert not re.search(rb"20\d\d-\d\d-\d\d|/tmp/|/work/", text)  # no dates, no absolute paths


def test_cli_codegen_twice_identical_trees(workdir, fcnn_onnx):
    a, b = workdir / "cli_a", workdir / "cli_b"
    for out in (a, b):
        proc = _cli("codegen", str(fcnn_onnx), "--out", str(out), "--l1", "8k", "--cores", "2")
        assert proc.returncode == 0, proc.stderr
    assert _tree(a) == _tree(b)
    assert {"network.c", "network.h", "weights.c", "main.c", "Makefile", "Makefile.host", "Makefile.rv32",
            "layer_00_conv1.c", "runtime/include/d2d_kernels.h"} <= set(_tree(a))


def test_cli_codegen_plan_file_and_conflicting_overrides(workdir, fcnn_onnx):
    plan_path = workdir / "plan_8k.json"
    assert _cli("report", str(fcnn_onnx), "--l1", "8k", "--plan", str(plan_path)).returncode == 0
    out = workdir / "from_plan"
    proc = _cli("codegen", str(fcnn_onnx), "--out", str(out), "--plan", str(plan_path))
    assert proc.returncode == 0, proc.stderr
    here = make_project(workdir / "planned_here", read_onnx(fcnn_onnx), {"l1": L1_8K}, model_name=fcnn_onnx.name)
    generated = {k: v for k, v in _tree(out).items() if not k.startswith("runtime/")}  # runtime: copied as is
    assert generated == {k: v for k, v in _tree(here).items() if not k.startswith("runtime/")}
    bad = _cli("codegen", str(fcnn_onnx), "--out", str(workdir / "never"), "--plan", str(plan_path), "--l1", "4k")
    assert bad.returncode == 2 and not (workdir / "never").exists()


def test_cli_errors_exit_2_with_one_line_and_write_nothing(workdir, fcnn_onnx):
    out = workdir / "too_small"
    proc = _cli("codegen", str(fcnn_onnx), "--out", str(out), "--l1", "512")
    assert proc.returncode == 2 and not out.exists()
    assert proc.stderr.startswith("error: L1 tile budget 512 B is too small") and "layer '" in proc.stderr \
        and len(proc.stderr.strip().splitlines()) == 1
    assert not [p for p in workdir.iterdir() if p.name.startswith(".too_small")]
    proc = _cli("verify", str(fcnn_onnx), "--backend", "host", "--inputs", "1")
    assert proc.returncode == 2 and "need --build DIR" in proc.stderr


def test_atomic_write_leaves_nothing_on_failure(tmp_path, fcnn, monkeypatch):
    files = generate(fcnn, plan_network(fcnn, load_target("gap8", {})))
    real_write = Path.write_bytes
    calls = {"n": 0}

    def failing_write(self, data):
        calls["n"] += 1
        if calls["n"] == 7:
            raise OSError(28, "No space left on device")
        return real_write(self, data)

    monkeypatch.setattr(Path, "write_bytes", failing_write)
    with pytest.raises(OSError):
        write_project(tmp_path / "proj", files)
    assert list(tmp_path.iterdir()) == []  # neither the project nor a temp dir
    monkeypatch.setattr(Path, "write_bytes", real_write)
    write_project(tmp_path / "proj", files)
    before = _tree(tmp_path / "proj")
    calls["n"] = 0
    monkeypatch.setattr(Path, "write_bytes", failing_write)
    with pytest.raises(OSError):
        write_project(tmp_path / "proj", {**files, "network.c": b"changed"})
    assert _tree(tmp_path / "proj") == before  # the previous project is untouched
    assert [p.name for p in tmp_path.iterdir()] == ["proj"]


def test_fingerprint_survives_onnx_and_sees_one_weight(tmp_path):
    from d2d_deploy.codegen.emit import graph_fingerprint

    graph = testing.random_graph("add", 2)
    write_onnx(graph, tmp_path / "m.onnx")
    assert graph_fingerprint(read_onnx(tmp_path / "m.onnx")) == graph_fingerprint(graph)
    before = graph_fingerprint(graph)
    graph.layers[-1].weight.flat[3] ^= 1
    assert graph_fingerprint(graph) != before


def test_refuses_to_replace_a_foreign_directory(tmp_path, fcnn):
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep me")
    with pytest.raises(D2DError, match="not a d2d-deploy project"):
        write_project(tmp_path / "mine", generate(fcnn, plan_network(fcnn, load_target("gap8", {}))))
    assert (tmp_path / "mine" / "notes.txt").read_text() == "keep me"


def test_plan_of_another_model_is_rejected(fcnn):
    other = testing.random_graph("conv3x3_s2", 0)
    with pytest.raises(D2DError, match="re-plan for this model"):
        generate(fcnn, plan_network(other, load_target("gap8", {})))
    plan = plan_network(fcnn, load_target("gap8", {"l1": L1_8K}))
    plan.layers[1].l1.in_bytes = 100  # a hand-edited plan whose buffers are too small
    with pytest.raises(D2DError, match=r"layer 'conv2'.*tile 0 needs \d+ B of L1 input, the plan gives 100 B"):
        generate(fcnn, plan)
    plan = plan_network(fcnn, load_target("gap8", {"l1": L1_8K}))
    t0 = plan.layers[2].tiles[0]
    plan.layers[2].tiles[0] = dataclasses.replace(t0, in_h=(t0.in_h[0], t0.in_h[1] - 1))  # a halo row short
    with pytest.raises(D2DError, match=r"layer 'conv3'.*tile 0: input .* smaller than its .* windows"):
        generate(fcnn, plan)


def _apply_xfer(flat: np.ndarray, x) -> np.ndarray:
    """What the C's copy does, per the d2d_xfer_t comment: gather the chunks in L1 order."""
    out = []
    for o in range(x.n_outer):
        for k in range(x.count):
            start = x.l2_off + o * x.outer_stride + k * x.stride
            out.append(flat[start:start + x.chunk])
    return np.concatenate(out)


@pytest.mark.parametrize("kind,overrides", [("dwconv", {"l1": 2048}), ("add", {"l1": 4096}),
                                            ("conv5x5", {"l1": L1_8K, "double_buffer": False})])
def test_dma_descriptors_move_exactly_the_tiles(kind, overrides):
    graph = testing.random_graph(kind, 1)
    plan = plan_network(graph, load_target("gap8", overrides))
    for src in layer_sources(graph, plan):
        in_shape = graph.tensor(src.layer.inputs[0]).shape
        out_shape = graph.tensor(src.layer.output).shape
        x_in = np.arange(int(np.prod(in_shape))).reshape(in_shape)
        x_out = np.arange(int(np.prod(out_shape))).reshape(out_shape)
        for t, row in zip(src.plan.tiles, src.tiles):
            want_in = x_in[t.in_h[0]:t.in_h[1], t.in_w[0]:t.in_w[1], t.in_c[0]:t.in_c[1]].ravel()
            want_out = x_out[t.out_h[0]:t.out_h[1], t.out_w[0]:t.out_w[1], t.out_c[0]:t.out_c[1]].ravel()
            np.testing.assert_array_equal(_apply_xfer(x_in.ravel(), row.xin), want_in)
            np.testing.assert_array_equal(_apply_xfer(x_out.ravel(), row.xout), want_out)
            assert row.xin.count * row.xin.chunk <= 65535 and (row.xin.count == 1 or row.xin.stride <= 65535)


def test_slots_never_overwrite_live_data():
    """Replay of the C loop's order (loads of tile i+1 issued before tile i computes when
    double-buffered, after it otherwise): every tile must find its own input and channels in
    the slots it names when it computes."""
    graph = testing.fcnn_like_graph(0)
    for overrides in ({"l1": L1_8K}, {"l1": L1_8K, "double_buffer": False}, {"l1": 4096}, {}):
        plan = plan_network(graph, load_target("gap8", overrides))
        for src in layer_sources(graph, plan):
            tiles, rows, double = src.plan.tiles, src.tiles, src.plan.l1.buffers == 2
            held_in, held_w = {}, {}

            def load(k):
                if rows[k].load_in:
                    held_in[rows[k].in_slot] = (tiles[k].in_h, tiles[k].in_w, tiles[k].in_c)
                if rows[k].load_params:
                    held_w[rows[k].w_slot] = tiles[k].out_c

            load(0)
            for i, (t, row) in enumerate(zip(tiles, rows)):
                if double and i + 1 < len(tiles):
                    load(i + 1)
                assert held_in[row.in_slot] == (t.in_h, t.in_w, t.in_c), (src.layer.name, i)
                if src.layer.op in ("conv", "dwconv", "linear", "avgpool"):
                    assert held_w[row.w_slot] == t.out_c, (src.layer.name, i)
                assert max(row.out_slot, row.in_slot, row.w_slot) < src.plan.l1.buffers
                if not double and i + 1 < len(tiles):
                    load(i + 1)


# ---- the C build and the verify CLI ------------------------------------------------------

@needs_gcc
def test_patched_weight_is_caught_with_exit_1(workdir, fcnn_default_project, fcnn, fcnn_onnx):
    project = workdir / "patched"
    shutil.copytree(fcnn_default_project, project)
    weights = (project / "weights.c").read_text()
    layer = fcnn.layer("conv3")
    old = int(layer.weight.flat[0])
    new = -127 if old >= 0 else 127
    head = re.search(r"const int8_t d2d_w_l02_conv3\[\d+\][^=]*= \{\n    (-?\d+),", weights)
    assert head and int(head.group(1)) == old
    (project / "weights.c").write_text(weights[:head.start(1)] + str(new) + weights[head.end(1):])
    # the expected first mismatch, from the simulator on the patched graph
    images = load_frames(fcnn, 2, seed=0)
    want = simulate(fcnn, images)["conv3"]
    layer.weight.flat[0] = new
    try:
        got = simulate(fcnn, images)["conv3"]
    finally:
        layer.weight.flat[0] = old
    f, h, w, c = (int(v) for v in np.argwhere(got != want)[0])
    proc = _cli("verify", str(fcnn_onnx), "--build", str(project), "--backend", "host", "--inputs", "2")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "conv1: Errors: 0 out of" in proc.stdout and "conv2: Errors: 0 out of" in proc.stdout
    assert re.search(r"conv3: Errors: [1-9]", proc.stdout)
    assert (f"layer conv3 (tensor conv3), frame {f}, index (h={h}, w={w}, c={c}): actual {got[f, h, w, c]}, "
            f"expected {want[f, h, w, c]}") in proc.stderr


@needs_gcc
def test_verify_cli_host_ok(fcnn_default_project, fcnn_onnx):
    proc = _cli("verify", str(fcnn_onnx), "--build", str(fcnn_default_project), "--backend", "host", "--inputs", "2")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "decode: Errors: 0 out of 8" in proc.stdout


def test_verify_rejects_a_project_of_another_model(workdir, fcnn_onnx):
    other = make_project(workdir / "other_model", testing.random_graph("pointwise", 0))
    proc = _cli("verify", str(fcnn_onnx), "--build", str(other), "--backend", "host", "--inputs", "1")
    assert proc.returncode == 2 and "generated from another model" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


@needs_gcc
def test_warnings_are_errors(workdir, fcnn_default_project):
    project = workdir / "warning"
    shutil.copytree(fcnn_default_project, project)
    with open(project / "network.c", "a") as f:
        f.write("\nstatic int unused_helper(int x) { return x; }\n")
    with pytest.raises(BuildError, match=r"host build failed: network\.c:\d+:\d+: error: .*unused"):
        cbuild.build(project, "host")


def test_missing_tool_names_it_and_make_setup(monkeypatch, tmp_path):
    monkeypatch.setattr(cbuild.shutil, "which", lambda tool: None if tool == "qemu-system-riscv32" else "/usr/bin/" + tool)
    with pytest.raises(BuildError, match=r"qemu-system-riscv32 not found .*`make setup`"):
        cbuild.build(tmp_path, "rv32")


def test_makefiles_carry_the_strict_flags(fcnn_default_project):
    host = (fcnn_default_project / "Makefile.host").read_text()
    rv32 = (fcnn_default_project / "Makefile.rv32").read_text()
    for flags in (host, rv32):
        assert all(f in flags for f in ("-std=c99", "-Wall", "-Wextra", "-Werror"))
    assert "-fsanitize=address,undefined" in host and "-O2" in host
    assert "-march=rv32imac -mabi=ilp32" in rv32 and "-O3" in rv32 and "--oslib=semihost" in rv32
    assert os.path.getsize(fcnn_default_project / "Makefile") > 0
