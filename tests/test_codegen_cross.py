"""Codegen, rung 5: the generated C cross-compiled for RV32IMC and run under QEMU equals the
numpy simulator on every layer; instruction counts and ELF sizes are reported.

Covering subset of the configuration space (not the full cross product):
  FCNN-like: default target (36.7 KB L1, 8 cores, double-buffered), 8 KiB / 1 core / single,
             8 KiB / 2 cores / double;
  every tests/random_graphs.py kind at 8 KiB with cores 8/1/2 and double buffering alternating;
  every testnets.TEST_NETWORKS network at 8 KiB, 8 cores, double-buffered.
"""
from __future__ import annotations

import shutil

import numpy as np
import pytest

from rungs import rung_unavailable

import random_graphs as testing
from d2d_deploy.codegen import build as cbuild
from d2d_deploy.errors import BuildError
from d2d_deploy.verify.c_backends import perf_summary
from test_codegen_support import (assert_exact, build_shared, frames, make_project, quantized_test_network,
                                  run_and_compare, zoo_names)

pytestmark = pytest.mark.cross


@pytest.fixture(scope="module", autouse=True)
def rv32_tools():
    missing = [t for t in cbuild.TOOLS["rv32"] if shutil.which(t) is None]
    if missing:
        rung_unavailable(f"needs {', '.join(missing)}")
L1_8K = 8 * 1024


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("codegen_rv32")


@pytest.fixture(scope="module")
def fcnn():
    return testing.fcnn_like_graph(seed=4)


@pytest.fixture(scope="module")
def fcnn_default(workdir, fcnn):
    project = make_project(workdir / "fcnn_default", fcnn)
    report, result = run_and_compare(project, "rv32", fcnn, frames(fcnn, 3, seed=2))
    return project, report, result


def test_rv32_fcnn_default(fcnn_default):
    _, report, _ = fcnn_default
    assert_exact(report)
    assert report.frames == 3


@pytest.mark.parametrize("overrides", [{"l1": L1_8K, "cores": 1, "double_buffer": False},
                                       {"l1": L1_8K, "cores": 2, "double_buffer": True}],
                         ids=["8KiB-1core-single", "8KiB-2cores-double"])
def test_rv32_fcnn_small_l1(workdir, fcnn, overrides):
    project = make_project(workdir / f"fcnn_{overrides['cores']}", fcnn, overrides)
    report, _ = run_and_compare(project, "rv32", fcnn, frames(fcnn, 2, seed=3))
    assert_exact(report)


@pytest.mark.parametrize("i,kind", list(enumerate(testing.KINDS)), ids=list(testing.KINDS))
def test_rv32_testing_kinds(workdir, i, kind):
    graph = testing.random_graph(kind, seed=100 + i)
    overrides = {"l1": L1_8K, "cores": (8, 1, 2)[i % 3], "double_buffer": i % 2 == 1}
    project = make_project(workdir / f"kind_{kind}", graph, overrides)
    report, _ = run_and_compare(project, "rv32", graph, frames(graph, 3, seed=i))
    assert_exact(report)


@pytest.mark.parametrize("name", zoo_names())
def test_rv32_test_networks(workdir, name):
    graph = quantized_test_network(name)
    project = make_project(workdir / f"net_{name}", graph, {"l1": L1_8K, "cores": 8, "double_buffer": True})
    report, _ = run_and_compare(project, "rv32", graph, frames(graph, 2, seed=7))
    assert_exact(report)


def test_rv32_counters_and_sizes(fcnn_default, fcnn):
    project, _, result = fcnn_default
    perf = result.perf.astype(np.int64)  # [frames, layers, (total, kernel, dma)]
    assert perf.shape == (3, len(fcnn.layers), 3)
    assert (perf[..., 1] > 0).all() and (perf[..., 2] > 0).all()
    assert (perf[..., 1] + perf[..., 2] <= perf[..., 0]).all()  # kernel + DMA inside the layer's count
    summary = perf_summary(fcnn, result.perf, cbuild.section_sizes(project))
    # a direct conv retires at least mul + add per MAC and, for these kernels, well under 20
    assert 2.0 <= summary["kernel_instr_per_mac"] < 20.0
    sizes = summary["sizes_bytes"]["project"]
    weights = sum(layer.weight.size for layer in fcnn.layers if layer.weight is not None)
    assert sizes["rodata"] >= weights  # the weights are const arrays in .rodata
    assert sizes["text"] > 0


def test_rv32_warnings_are_errors(workdir, fcnn_default):
    project = workdir / "warning"
    shutil.copytree(fcnn_default[0], project)
    with open(project / "weights.c", "a") as f:
        f.write("\nstatic const int unused_table[1] = {0};\n")
    with pytest.raises(BuildError, match=r"rv32 build failed: weights\.c:\d+:\d+: error: .*unused"):
        build_shared(project, "rv32")
