"""Static L2 plan: no two buffers alive at the same time overlap, lifetimes follow the graph
(residual branches stay alive), lower bound and L2-overflow error. Expected sizes are derived
here from the shapes."""
import random

import pytest

from d2d_deploy.errors import BudgetError
from d2d_deploy.planner.l2 import place_greedy_by_size, plan_l2
from d2d_deploy.planner.plan import plan_network
from d2d_deploy.planner.types import L2Buffer
from d2d_deploy.targets import load_target
from planner_graphs import fcnn_graph, residual_graph

RESERVE = 66560  # gap8.json code reserve


def assert_no_overlap(buffers):
    for i, a in enumerate(buffers):
        for b in buffers[i + 1:]:
            if a.first <= b.last and b.first <= a.last:  # alive at the same time
                assert a.offset + a.size <= b.offset or b.offset + b.size <= a.offset, (a, b)


def alive_bytes_by_layer(graph):
    """Independent liveness: tensor t is alive during layer i if produced at or before i and read
    at or after i (network outputs: to the end); plus two camera frames always."""
    n = len(graph.layers)
    frame = 1
    for s in graph.tensor(graph.input).shape:
        frame *= s
    out = []
    for i in range(n):
        total = 2 * frame
        for j, layer in enumerate(graph.layers):
            readers = [k for k, other in enumerate(graph.layers) if layer.output in other.inputs]
            end = n - 1 if layer.output in graph.outputs else max(readers, default=j)
            if j <= i <= end:
                total += graph.tensor(layer.output).nbytes
        out.append(total)
    return out


def test_residual_network_buffers_never_overlap_while_alive():
    graph = residual_graph()
    target = load_target("gap8", {})
    l2 = plan_l2(graph, target, plan_network(graph, target).layers)
    arena = [b for b in l2.buffers if b.kind != "weights"]
    assert_no_overlap(l2.buffers)
    by_name = {b.name: b for b in l2.buffers}
    # the skip tensor lives from its producer (stem, layer 0) to the add (layer 3)
    assert (by_name["stem"].first, by_name["stem"].last) == (0, 3)
    assert (by_name["input_frame.0"].first, by_name["input_frame.1"].last) == (-1, len(graph.layers) - 1)
    assert "input" not in by_name  # the graph input is whichever camera frame is current
    assert all(b.offset % 4 == 0 for b in l2.buffers)
    # weights after the arena, back to back (4-byte aligned), one buffer per array
    weights = sorted((b for b in l2.buffers if b.kind == "weights"), key=lambda b: b.offset)
    assert weights[0].offset >= max(b.offset + b.size for b in arena)
    assert by_name["res.kappa2"].size == 4 and by_name["fc.weight"].size == 10 * 16
    live = alive_bytes_by_layer(graph)
    assert l2.live_bytes == live
    weights_bytes = sum(-(-b.size // 4) * 4 for b in weights)
    assert l2.tables_bytes > 0  # measured against the rv32 ELF in test_l2_accounting.py
    assert l2.lower_bound == RESERVE + weights_bytes + l2.tables_bytes + max(live)
    assert l2.used == RESERVE + l2.arena_bytes + l2.weights_bytes + l2.tables_bytes >= l2.lower_bound


def test_fcnn_l2_plan_and_overflow_error():
    graph = fcnn_graph()
    # weights: 7,528 int8 conv weights + 8 B kappa/lambda x 99 channels + 3 x 256 B LUTs
    weights = 7528 + 8 * (8 + 8 + 16 + 32 + 32 + 3) + 768
    # peak during conv2: two 160x160 frames + conv1 out (160x160x8) + conv2 out (80x80x8)
    peak = 2 * 25600 + 204800 + 51200
    plan = plan_network(graph, load_target("gap8", {}))
    assert plan.l2_weights_bytes == weights
    assert plan.l2_lower_bound == RESERVE + weights + plan.l2_tables_bytes + peak
    assert plan.l2_lower_bound <= plan.l2_used <= plan.l2_capacity
    assert plan.l2_used <= 1.05 * plan.l2_lower_bound
    assert plan.l2_peak_layer == "conv2"
    assert_no_overlap(plan.l2_buffers)
    capacity = 300 * 1024
    with pytest.raises(BudgetError) as err:
        plan_network(graph, load_target("gap8", {"l2": "300KiB"}), use_l3=False)  # the L2-only message
    msg = str(err.value)
    assert "layer 'conv2'" in msg and f"{plan.l2_used - capacity:,} B over" in msg and "307,200 B" in msg


def test_greedy_placement_on_random_lifetimes():
    rng = random.Random(7)
    for trial in range(30):
        bufs = []
        for k in range(rng.randint(1, 25)):
            first = rng.randint(-1, 15)
            bufs.append(L2Buffer(f"t{k}", "activation", 0, rng.randint(1, 5000), first, rng.randint(first, 16)))
        arena = place_greedy_by_size(bufs, 4)
        assert_no_overlap(bufs)
        assert all(b.offset % 4 == 0 and b.offset + b.size <= arena for b in bufs)
        peak = max(sum(b.size for b in bufs if b.first <= t <= b.last) for t in range(-1, 17))
        assert arena >= peak
