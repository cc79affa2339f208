"""The compile driver runs the passes in order and its checks catch a broken artifact after each."""
from __future__ import annotations

import numpy as np
import pytest

from d2d_deploy import driver
from d2d_deploy.targets import load_target
from random_graphs import random_graph
from testnets import TEST_NETWORKS


def _frames(shape, n=4):
    c, h, w = shape
    return lambda: np.random.default_rng(0).integers(0, 256, (n, h, w, c), dtype=np.uint8)


def test_compile_model_runs_every_pass_in_order_and_emits_a_project():
    factory, shape = TEST_NETWORKS["residual"]
    art = driver.compile_model(factory(0), "random", load_target("gap8"), calib_frames=4, progress=False)
    assert art.passes == ["capture", "calibrate", "int_params", "lower", "plan", "codegen"]
    assert "network.c" in art.files and art.graph.layers[0].name in art.files["network.c"].decode()


def test_qat_pass_runs_between_int_params_and_lower():
    factory, shape = TEST_NETWORKS["odd_plain"]
    seen = []
    art = driver.front_end(factory(0), shape, "odd", _frames(shape), 1 / 255, "minmax",
                           qat=lambda qnet: seen.append(qnet.mode) or {"epochs": 0}, progress=False)
    assert seen == ["fake"] and art.passes == ["capture", "calibrate", "int_params", "qat", "lower"]
    assert art.ptq_graph is not None and art.qat_history == {"epochs": 0}


def test_a_float_graph_with_a_dangling_input_fails_the_capture_check():
    factory, shape = TEST_NETWORKS["odd_plain"]
    art = driver.front_end(factory(0), shape, "odd", _frames(shape), 1 / 255, "minmax", progress=False)
    art.float_graph.layers[1].inputs = ["nowhere"]
    with pytest.raises(driver.PassError, match="after pass capture: layer .* reads nowhere"):
        driver.check("capture", art)


def test_a_proof_that_does_not_hold_fails_the_int_params_check():
    factory, shape = TEST_NETWORKS["odd_plain"]
    art = driver.front_end(factory(0), shape, "odd", _frames(shape), 1 / 255, "minmax", progress=False)
    first = next(q.name for q in art.qnet.qlayers if q.op != "maxpool")
    art.proofs[first].bound = np.array([2**31], np.int64)
    with pytest.raises(driver.PassError, match=f"after pass int_params: layer '{first}': bound 2147483648"):
        driver.check("int_params", art)


def test_an_inconsistent_int_graph_fails_the_lower_check():
    art = driver.Artifacts(graph=random_graph("conv3x3_s1", seed=0))
    driver.check("lower", art)
    art.graph.layers[0].kappa = art.graph.layers[0].kappa[:-1]
    with pytest.raises(driver.PassError, match="after pass lower: .*kappa"):
        driver.check("lower", art)


def test_a_project_whose_manifest_names_another_graph_fails_the_codegen_check():
    graph = random_graph("pointwise", seed=0)
    art = driver.back_end(graph, load_target("gap8"))
    art.graph = random_graph("pointwise", seed=1)
    with pytest.raises(driver.PassError, match="after pass codegen"):
        driver.check("codegen", art)
