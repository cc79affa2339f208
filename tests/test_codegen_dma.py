"""The host DMA behaves like one (d2d_runtime_seq.c): a generated project with one wait removed,
or a prefetch aimed at the slot still being read, fails rung 4 at that very layer; the tile
loop's job ring keeps within the DMA's counters (2 of them still give bit-exact results); the
random completion order (D2D_DMA_RANDOM_SEED) is bit-exact on correct code; and a network with
every layer kind runs bit-exact under it.

Expected values come from d2d_deploy.sim; the faults are injected into copies of generated
projects, the way a regression in the templates would put them there.
"""
from __future__ import annotations

import json
import re
from importlib import resources
import subprocess
from pathlib import Path

import pytest

import random_graphs as testing
from d2d_deploy.codegen.emit import generate
from d2d_deploy.codegen.layer_sources import layer_sources
from d2d_deploy.codegen.project import write_project
from d2d_deploy.codegen.tile_table import SHAPE_BITS
from d2d_deploy.onnx_io import write_onnx
from d2d_deploy.planner.plan import plan_network
from d2d_deploy.targets import load_target
from rungs import host_tools  # noqa: F401 (a fixture)
from test_codegen_support import assert_exact, copy_project, frames, make_project, run_and_compare, verify_host
from test_gap_sdk import all_ops_graph

L1_8K = 8 * 1024
pytestmark = pytest.mark.usefixtures("host_tools")


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("codegen_dma")


@pytest.fixture(scope="module")
def fcnn():
    return testing.fcnn_like_graph(seed=5)


@pytest.fixture(scope="module")
def fcnn_onnx(workdir, fcnn) -> Path:
    path = workdir / "fcnn.q.onnx"
    write_onnx(fcnn, path)
    return path


@pytest.fixture(scope="module")
def fcnn_project(workdir, fcnn) -> Path:
    return make_project(workdir / "fcnn", fcnn, model_name="fcnn.q.onnx")


def _patched(src: Path, dst: Path, file: str, old: str, new: str, count: int = 1) -> Path:
    copy_project(src, dst)
    text = (dst / file).read_text()
    assert text.count(old) == count, f"{file}: {old!r} found {text.count(old)} times"
    (dst / file).write_text(text.replace(old, new))
    return dst


def _verify_host(onnx: Path, project: Path) -> subprocess.CompletedProcess:
    return verify_host(onnx, project, inputs=2)


def _first_bad_layer(proc: subprocess.CompletedProcess) -> str:
    match = re.search(r"layer (\S+) \(tensor", proc.stderr)
    assert match, proc.stdout + proc.stderr
    return match.group(1)


def _assert_fails_at(proc: subprocess.CompletedProcess, layer: str, before: list[str]) -> None:
    """The host rung fails at `layer`: the first mismatching layer (exit 1, earlier layers
    exact), or the run stopping inside that layer (exit 2): the runtime's check or a sanitizer
    (poison read as kappa overflows int32)."""
    if proc.returncode == 2:
        assert re.search(rf"host run failed \(exit -?\d+\) in layer {layer} \(frame 0\): ", proc.stderr), proc.stderr
        return
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert _first_bad_layer(proc) == layer
    for name in before:
        assert f"{name}: Errors: 0 out of" in proc.stdout
    assert re.search(rf"{layer}: Errors: [1-9]", proc.stdout)


def test_correct_project_passes(fcnn_onnx, fcnn_project):
    proc = _verify_host(fcnn_onnx, fcnn_project)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def _without_wait(project: Path, dst: Path, wait_line: str, layer: str) -> Path:
    """A copy of `project` whose tile loop skips the wait call `wait_line` in `layer` only."""
    call = wait_line.strip().split(";")[0] + ";"
    out = _patched(project, dst, "d2d_exec.c", wait_line,
                   f'        if (strcmp(L->name, "{layer}") != 0) /* injected: {layer} skips this wait */\n'
                   f"            {call}\n")
    text = (out / "d2d_exec.c").read_text()
    (out / "d2d_exec.c").write_text(text.replace("#include <stddef.h>\n", "#include <stddef.h>\n#include <string.h>\n"))
    return out


def test_a_removed_load_wait_fails_at_that_layer(workdir, fcnn_onnx, fcnn_project):
    project = _without_wait(fcnn_project, workdir / "no_load_wait", "        wait_all(&ring, &load_jobs[set]);\n", "conv3")
    _assert_fails_at(_verify_host(fcnn_onnx, project), "conv3", ["conv1", "conv2"])


def test_a_removed_store_wait_fails_at_that_layer(workdir, fcnn_onnx, fcnn_project):
    """conv2 computes into an output slot whose previous store has not been waited for."""
    project = _without_wait(fcnn_project, workdir / "no_store_wait",
                            "        wait_all(&ring, &store_jobs[set]); /* the store that last used this output slot */\n",
                            "conv2")
    _assert_fails_at(_verify_host(fcnn_onnx, project), "conv2", ["conv1"])


def test_a_prefetch_into_the_slot_being_read_fails_at_that_layer(workdir, fcnn, fcnn_onnx, fcnn_project):
    """Tile 1 of conv3 is made to load into tile 0's input slot: the tile loop starts its
    prefetch right before tile 0's compute (d2d_exec.c), into the bytes tile 0 then computes
    from. Copying at the wait alone would hide it (tile 1's copy lands after tile 0's
    compute); the host DMA poisons the destination from issue to wait, so tile 0 reads
    poison."""
    src = layer_sources(fcnn, plan_network(fcnn, load_target("gap8", {})))[2]
    assert src.layer.name == "conv3" and src.plan.l1.buffers == 2
    assert src.tiles[0].in_slot == 0 and src.tiles[1].in_slot == 1 and src.tiles[1].load_in == 1
    project = workdir / "prefetch_clash"
    copy_project(fcnn_project, project)
    lines = (project / "layer_02_conv3.c").read_text().splitlines(keepends=True)
    row = next(i for i, line in enumerate(lines) if line.startswith("static const d2d_tile_t tiles[")) + 2  # tile 1
    fields = re.match(r"(    \{\d+, \d+, \d+, )(\d+)(\},.*)", lines[row], re.S)
    in_slot_bit = 1 << SHAPE_BITS  # shape_flags = shape | in_slot << SHAPE_BITS | ... (codegen/tile_table.py)
    assert fields and int(fields.group(2)) & in_slot_bit  # tile 1 loads into slot 1
    lines[row] = fields.group(1) + str(int(fields.group(2)) & ~in_slot_bit) + fields.group(3)
    (project / "layer_02_conv3.c").write_text("".join(lines))
    proc = _verify_host(fcnn_onnx, project)
    _assert_fails_at(proc, "conv3", ["conv1", "conv2"])
    assert proc.returncode == 1  # a mismatch of the output, not a refusal of the runtime


@pytest.mark.parametrize("seed", ["1", "20241215"])
def test_random_completion_order_is_bit_exact(workdir, fcnn, monkeypatch, seed):
    monkeypatch.setenv("D2D_DMA_RANDOM_SEED", seed)
    project = make_project(workdir / f"fcnn_8k_random_{seed}", fcnn, {"l1": L1_8K, "cores": 2})
    report, result = run_and_compare(project, "host", fcnn, frames(fcnn, 2, seed=1))
    assert f"DMA jobs complete in random order (seed {seed})" in result.log
    assert_exact(report)


def test_two_dma_counters_still_bit_exact(workdir, fcnn, tmp_path):
    """A target whose DMA has 2 counters: the ring serialises the channel-sliced tiles' copies
    (the host aborts past the limit, so finishing proves the limit held)."""
    raw = json.loads((resources.files("d2d_deploy.targets") / "gap8.json").read_text())
    raw["dma"]["max_outstanding_transfers"] = 2
    (tmp_path / "gap8_2dma.json").write_text(json.dumps(raw))
    target = load_target(str(tmp_path / "gap8_2dma.json"), {"l1": L1_8K})
    plan = plan_network(fcnn, target)
    assert max(r.xout.n_outer for s in layer_sources(fcnn, plan) for r in s.tiles) > 2  # a store alone needs more
    project = workdir / "fcnn_2dma"
    write_project(project, generate(fcnn, plan))
    assert "-DD2D_DMA_MAX_OUTSTANDING=2" in (project / "Makefile.host").read_text()
    report, _ = run_and_compare(project, "host", fcnn, frames(fcnn, 2, seed=2))
    assert_exact(report)


def test_every_layer_kind_bit_exact_with_random_completion(workdir, monkeypatch):
    monkeypatch.setenv("D2D_DMA_RANDOM_SEED", "7")
    graph = all_ops_graph()
    project = make_project(workdir / "all_ops", graph, {"l1": 4096})
    report, _ = run_and_compare(project, "host", graph, frames(graph, 3, seed=3))
    assert_exact(report)


def test_target_without_the_dma_counter_limit_is_refused(fcnn, tmp_path):
    from d2d_deploy.errors import D2DError

    raw = json.loads((resources.files("d2d_deploy.targets") / "gap8.json").read_text())
    del raw["dma"]["max_outstanding_transfers"]
    (tmp_path / "gap8_nolimit.json").write_text(json.dumps(raw))
    plan = plan_network(fcnn, load_target(str(tmp_path / "gap8_nolimit.json")))
    with pytest.raises(D2DError, match=r"dma\.max_outstanding_transfers must be an integer >= 1, got None"):
        generate(fcnn, plan)
