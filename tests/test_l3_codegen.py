"""L3 in the generated C (issue 12, codegen/runtime side), on the planner's own L3 plans:
networks that do not fit L2 run bit-exact, every layer, on host and rv32 -- the Frontnet
baseline and a network with 1.08 MB of weights (params streamed L3 -> L2 stream slot ahead of
use), the Frontnet and the FCNN at forced small L2 budgets (activations spilled to L3 too, run
in row groups), at a small L1, and with random DMA/L3 completion; the C-level checks bite on a
removed L3 wait, a prefetch moved into a slot still in use and a removed row-group load wait;
a network that fits L2 generates exactly what it generated before L3; the L3 image holds each
layer's params at its offset; gvsoc refuses an L3 project; bad L3 plans are refused.

Expected values come from d2d_deploy.sim; faults are injected into copies of generated projects.
"""
from __future__ import annotations

import dataclasses
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import random_graphs as testing
from rungs import host_tools, rung_unavailable  # noqa: F401 (host_tools: a fixture)
from test_codegen_support import assert_exact, copy_project, frames, make_project, run_and_compare, verify_host
from testnets import OVER_L2_NETWORKS
from d2d_deploy import quantize
from d2d_deploy.codegen.emit import generate
from d2d_deploy.codegen.layer_sources import c_ident
from d2d_deploy.codegen.project import write_project
from d2d_deploy.errors import D2DError
from d2d_deploy.onnx_io import write_onnx
from d2d_deploy.planner.plan import plan_network
from d2d_deploy.targets import load_target

pytestmark = pytest.mark.usefixtures("host_tools")
SMALL_L2 = {"frontnet": 300 * 1024, "fcnn": 152 * 1024}  # bytes: budgets that also spill activations


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("l3_codegen")


@pytest.fixture(scope="module")
def frontnet():
    from d2d_drone.models.frontnet import Frontnet

    return quantize(Frontnet().eval(), calib="random", calib_frames=8, progress=False)


@pytest.fixture(scope="module")
def heavy():
    factory, shape = OVER_L2_NETWORKS["heavy_params"]
    return quantize(factory(seed=0), calib="random", input_shape=shape, calib_frames=8, progress=False)


def _graph(request, name):
    return {"fcnn": lambda: testing.fcnn_like_graph(seed=5)}.get(name, lambda: request.getfixturevalue(name))()


def _plan(graph, overrides=None):
    return plan_network(graph, load_target("gap8", overrides or {}))


def _need_rv32(backend):
    if backend == "rv32":
        for tool in ("riscv64-unknown-elf-gcc", "qemu-system-riscv32"):
            if shutil.which(tool) is None:
                rung_unavailable(f"{tool} not found; run `make setup`")


def test_over_l2_networks_need_l3(frontnet, heavy):
    """Their params alone (Frontnet: with its activations) exceed the 512 KiB of L2: the planner streams some."""
    from d2d_deploy.planner.l2 import weight_arrays

    for graph, params_min in ((frontnet, 300_000), (heavy, 1_000_000)):
        plan = _plan(graph)
        assert sum(size for layer in graph.layers for _, size in weight_arrays(graph, layer)) > params_min
        assert any(lp.params_home == "l3" for lp in plan.layers) and plan.l2_capacity == 512 * 1024


@pytest.mark.parametrize("name,backend,overrides,spills", [
    ("frontnet", "host", {}, False), ("frontnet", "rv32", {}, False),
    ("heavy", "host", {}, False), ("heavy", "rv32", {}, False), ("heavy", "host", {"l1": 16384}, False),
    ("frontnet", "host", {"l2": SMALL_L2["frontnet"]}, True), ("frontnet", "rv32", {"l2": SMALL_L2["frontnet"]}, True),
    ("frontnet", "host", {"l2": SMALL_L2["frontnet"], "l1": 8192, "cores": 2}, True),
    ("fcnn", "host", {"l2": SMALL_L2["fcnn"]}, True), ("fcnn", "rv32", {"l2": SMALL_L2["fcnn"]}, True)])
def test_over_l2_bit_exact(request, workdir, name, backend, overrides, spills):
    _need_rv32(backend)
    graph = _graph(request, name)
    tag = "_".join(f"{k}{v}" for k, v in overrides.items())
    project = make_project(workdir / f"{name}_{backend}_{tag}", graph, overrides)
    streamed = json.loads((project / "manifest.json").read_text())["l3"]["streamed_layers"]
    network_c = (project / "network.c").read_text()
    assert streamed and "d2d_l3_wait" in network_c
    assert ("l3_run_rows(L, &l3_rows" in network_c) == spills
    for layer in streamed:  # their params are not in weights.c: only in the L3 image
        assert not re.search(rf"_l\d+_{c_ident(layer)}\[", (project / "weights.c").read_text())
    report, _ = run_and_compare(project, backend, graph, frames(graph, 3, seed=1))
    assert_exact(report)


def test_random_completion_order_is_bit_exact(workdir, frontnet, monkeypatch):
    monkeypatch.setenv("D2D_DMA_RANDOM_SEED", "12")
    project = make_project(workdir / "frontnet_random", frontnet, {"l2": SMALL_L2["frontnet"]})
    report, result = run_and_compare(project, "host", frontnet, frames(frontnet, 2, seed=2))
    assert "complete in random order (seed 12)" in result.log
    assert_exact(report)


def test_l3_image_holds_each_layers_params_at_its_offset(workdir, frontnet):
    plan = _plan(frontnet)
    project = workdir / "frontnet_image"
    write_project(project, generate(frontnet, plan))
    image = (project / "l3_image.bin").read_bytes()
    streamed = [(layer, lp) for layer, lp in zip(frontnet.layers, plan.layers) if lp.params_home == "l3"]
    assert streamed and len(image) == plan.l3_image_bytes == sum(lp.params_bytes for _, lp in streamed) > 200 * 1024
    for layer, lp in streamed:
        c_out = layer.weight.shape[0]
        w = layer.weight.astype(np.int8).tobytes()
        expected = w + bytes(-len(w) % 4) + layer.kappa.astype("<i4").tobytes() + layer.lambda_.astype("<i4").tobytes()
        assert len(layer.kappa) == c_out and image[lp.params_l3_offset:lp.params_l3_offset + lp.params_bytes] == expected
    assert f"#define D2D_L3_IMAGE_BYTES {len(image)}u" in (project / "network.h").read_text()
    assert "READFS_FILES += l3_image.bin" in (project / "Makefile").read_text()
    assert "l3_image.c" in (project / "Makefile.host").read_text() and "l3_image.c" not in (project / "Makefile").read_text()


def test_a_fitting_network_generates_what_it_did_before_l3(fcnn_plan_pair):
    """Rule zero: the same plan with the L3 fields at the contract's neutral defaults gives the
    same bytes, and no file, symbol or flag of the L3 machinery appears (the FCNN's project
    was also compared byte for byte with main's generator before this change)."""
    graph, plan, neutral = fcnn_plan_pair
    files, files_neutral = generate(graph, plan), generate(graph, neutral)
    assert files == files_neutral
    assert not any("l3" in name for name in files)
    for name in ("network.c", "network.h", "Makefile", "Makefile.host", "Makefile.rv32", "manifest.json"):
        assert not re.search(r"l3|L3", files[name].decode()), name
    assert "0x00400000" in files["Makefile.rv32"].decode()  # the memory map without room for an image


@pytest.fixture
def fcnn_plan_pair():
    graph = testing.fcnn_like_graph(seed=5)
    plan = plan_network(graph, load_target("gap8", {}))
    neutral = dataclasses.replace(plan, layers=[dataclasses.replace(lp) for lp in plan.layers])
    for lp in neutral.layers:
        lp.params_home, lp.params_l3_offset, lp.params_bytes, lp.params_slot = "l2", -1, 0, -1
        lp.params_issue_before, lp.row_groups = -1, []
    return graph, plan, neutral


# ---- faults injected into the generated C: the host rung must catch each --------------------

@pytest.fixture(scope="module")
def frontnet_onnx(workdir, frontnet) -> Path:
    path = workdir / "frontnet.q.onnx"
    write_onnx(frontnet, path)
    return path


@pytest.fixture(scope="module")
def frontnet_project(workdir, frontnet) -> Path:
    return make_project(workdir / "frontnet_faults", frontnet, {"l2": SMALL_L2["frontnet"]})


def _slot_clash(plan):
    """(first, second): two streamed layers of one slot, the second's copy issued after the first
    ran (the first not layer 0, so the host rung can name the layer a failure stops in)."""
    streamed = [(i, lp) for i, lp in enumerate(plan.layers) if lp.params_home == "l3"]
    users = {slot: [(i, lp) for i, lp in streamed if lp.params_slot == slot] for slot in {lp.params_slot for _, lp in streamed}}
    return next((a, b) for slot_users in users.values() for (a, la), (b, lb) in zip(slot_users, slot_users[1:])
                if a > 0 and lb.params_issue_before > a)


def _verify_host(onnx: Path, project: Path) -> subprocess.CompletedProcess:
    return verify_host(onnx, project, inputs=1)


def _fails_at(proc, layer: str) -> None:
    """Exit 1 with `layer` the first bad one, or exit 2 with the run stopped inside it."""
    if proc.returncode == 2:
        assert re.search(rf"host run failed \(exit -?\d+\) in layer {re.escape(layer)} \(frame 0\): ", proc.stderr), proc.stderr
        return
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert re.search(rf"layer {re.escape(layer)} \(tensor", proc.stderr), proc.stderr


def test_the_unfaulted_project_passes(frontnet_onnx, frontnet_project):
    proc = _verify_host(frontnet_onnx, frontnet_project)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_a_removed_l3_wait_fails_at_that_layer(workdir, frontnet, frontnet_onnx, frontnet_project):
    """The last streamed layer runs without waiting for its copy: it reads the poison."""
    last = [layer.name for layer, lp in zip(frontnet.layers, _plan(frontnet, {"l2": SMALL_L2["frontnet"]}).layers)
            if lp.params_home == "l3"][-1]
    project = copy_project(frontnet_project, workdir / "no_l3_wait")
    text = (project / "network.c").read_text()
    wait = "    d2d_l3_wait(&l3_jobs[l3_stream_of[i]]);\n"
    assert text.count(wait) == 1
    text = text.replace(wait, f'    if (strcmp(layers[i]->name, "{last}") != 0) /* injected */\n    ' + wait)
    (project / "network.c").write_text(text)
    _fails_at(_verify_host(frontnet_onnx, project), last)


def test_a_prefetch_into_the_slot_still_in_use_is_caught(workdir, frontnet, frontnet_onnx, frontnet_project):
    """A streamed layer's copy is issued before the previous user of its slot runs: into the
    slot while that layer's own copy is still in flight (and that layer then reads it)."""
    plan = _plan(frontnet, {"l2": SMALL_L2["frontnet"]})
    first, second = _slot_clash(plan)
    project = copy_project(frontnet_project, workdir / "l3_prefetch_clash")
    text = (project / "network.c").read_text()
    row = f"    {{ {second}u, {plan.layers[second].params_issue_before}u, "
    assert text.count(row) == 1
    (project / "network.c").write_text(text.replace(row, f"    {{ {second}u, {first}u, "))
    proc = _verify_host(frontnet_onnx, project)
    _fails_at(proc, frontnet.layers[first].name)
    assert "its L2 bytes overlap those of an L3 transfer still in flight (into L2)" in proc.stderr


def test_a_removed_row_group_load_wait_fails_at_that_layer(workdir, frontnet, frontnet_onnx, frontnet_project):
    """The first layer reading a spilled tensor computes its groups without waiting for the
    staged rows: it reads the poison."""
    plan = _plan(frontnet, {"l2": SMALL_L2["frontnet"]})
    spilled = {b.name for b in plan.l3_buffers if b.kind == "activation"}
    reader = next(layer.name for layer in frontnet.layers if set(layer.inputs) & spilled)
    project = copy_project(frontnet_project, workdir / "no_rows_wait")
    text = (project / "network.c").read_text()
    wait = "        rows_wait(R, load[slot]);\n"
    assert text.count(wait) == 1
    (project / "network.c").write_text(text.replace(wait, f'        if (strcmp(L->name, "{reader}") != 0) /* injected */\n    ' + wait))
    _fails_at(_verify_host(frontnet_onnx, project), reader)


# ---- plans codegen refuses -------------------------------------------------------------------

def test_a_plan_reusing_a_slot_in_flight_is_refused(frontnet):
    plan = _plan(frontnet)
    first, second = _slot_clash(plan)
    plan.layers[second].params_issue_before = first
    with pytest.raises(D2DError, match=rf"layer '{re.escape(frontnet.layers[second].name)}': its params are "
                                       rf"copied into l3_stream\.\d before layer {first}, while layer .* still uses that slot"):
        generate(frontnet, plan)


def test_a_row_group_missing_a_tiles_rows_is_refused(frontnet):
    plan = _plan(frontnet, {"l2": SMALL_L2["frontnet"]})
    lp = next(lp for lp in plan.layers if len(lp.row_groups) > 1)
    lp.row_groups[0]["in_h"] = [lp.row_groups[0]["in_h"][0], lp.row_groups[0]["in_h"][0] + 1]
    with pytest.raises(D2DError, match=rf"plan: layer '{re.escape(lp.name)}': row group .*: a tile has output rows"):
        generate(frontnet, plan)


def test_gvsoc_refuses_an_l3_project(workdir, frontnet, frontnet_onnx, frontnet_project):
    proc = subprocess.run([sys.executable, "-m", "d2d_deploy", "verify", str(frontnet_onnx), "--build",
                           str(frontnet_project), "--backend", "gvsoc", "--inputs", "1"], capture_output=True, text=True)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "streams params from L3" in lines[0], proc.stderr
