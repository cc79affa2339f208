"""The L3 step of the planner (planner/l3.py, l3_cost.py; issue 12, L3_CONTRACT.md).

Rule zero (a fitting network's plan is exactly the plan without the L3 step), stream-slot
prefetch invariants checked on every pair of layers, forced L2 budgets, activation spill row
groups against halos derived here from the conv arithmetic, the fits-nowhere error, the L3
copy estimate against a hand-derived timeline, and the plan.json round trip. Expected sizes
come from the shapes (layer.weight / kappa arrays), not from the planner's helpers.
"""
import csv
import io
import json

import pytest

from d2d_deploy.errors import BudgetError
from d2d_deploy.planner.plan import load_plan, plan_network, save_plan
from d2d_deploy.targets import load_target
from planner_graphs import GraphBuilder, fcnn_graph, residual_graph, single_layer_graphs
from random_graphs import KINDS, fcnn_like_graph, random_graph
from test_codegen_support import quantized_test_network, zoo_names
from test_planner_target import run_cli

RESERVE = 66560  # the L2 code reserve the plans below are worked out for (gap8.json's when they were)
BW, SETUP = 0.5, 400  # gap8.json l3.l3_l2_bytes_per_cycle, l3.transfer_setup_cycles


def gap8(overrides: dict | None = None) -> dict:
    """The gap8 target with the code reserve RESERVE, whatever gap8.json's is now: the Frontnet's
    streamed layers, its hand timeline and the fits-nowhere arithmetic below depend on it."""
    target = load_target("gap8", overrides or {})
    target["l2"]["code_reserve_bytes"] = RESERVE
    return target


def frontnet_graph():
    """The shapes of d2d_drone.models.frontnet (Frontnet baseline, 96x160): 307,264 B of params."""
    g = GraphBuilder("frontnet", (96, 160, 1))
    x = g.conv("stem.0", "input", 32, k=5, s=2)
    x = g.pool("stem.3", x, "maxpool", 2, 2)
    for block, (cout, stride) in {"block1": (32, 2), "block2": (64, 2), "block3": (128, 2)}.items():
        x = g.conv(f"{block}.0.0", x, cout, s=stride)
        x = g.conv(f"{block}.1.0", x, cout)
    g.linear("fc", x, 4)
    return g.build()


def expected_params(layer) -> int:
    """Packed params of a layer, from its arrays: each padded to 4 B."""
    def pad(n):
        return -(-n // 4) * 4
    arrays = [layer.weight, layer.kappa, layer.lambda_, getattr(layer, "kappa2", None), getattr(layer, "lut", None)]
    return sum(pad(a.nbytes) for a in arrays if a is not None)


def fitting_graphs():
    graphs = {"fcnn": fcnn_graph(), "fcnn_like": fcnn_like_graph(0), "residual": residual_graph()}
    graphs.update({name: g for name, (g, _) in single_layer_graphs().items()})
    graphs.update({f"random.{kind}": random_graph(kind, 0) for kind in KINDS})
    return graphs


@pytest.mark.parametrize("name", sorted(fitting_graphs()))
def test_rule_zero_fitting_plans_unchanged(name):
    graph = fitting_graphs()[name]
    target = gap8()
    with_l3, without = plan_network(graph, target), plan_network(graph, target, use_l3=False)
    assert with_l3.to_dict() == without.to_dict()  # every field, every layer
    assert with_l3.l3_buffers == [] and (with_l3.l3_capacity, with_l3.l3_used, with_l3.l3_image_bytes) == (0, 0, 0)
    assert not any(b.kind.startswith("l3") for b in with_l3.l2_buffers)
    for layer, lp in zip(graph.layers, with_l3.layers):
        assert (lp.params_home, lp.params_l3_offset, lp.params_slot, lp.params_issue_before) == ("l2", -1, -1, -1)
        assert lp.row_groups == [] and lp.l3_est == {}
        assert lp.params_bytes == expected_params(layer)


@pytest.mark.parametrize("name", zoo_names())
def test_rule_zero_test_networks(name):
    """Every testnets.TEST_NETWORKS network (quantized), default L1 and the 8 KiB of the C rungs."""
    graph = quantized_test_network(name)
    for overrides in ({}, {"l1": "8k"}):
        target = gap8(overrides)
        with_l3 = plan_network(graph, target)
        assert with_l3.to_dict() == plan_network(graph, target, use_l3=False).to_dict()
        assert with_l3.l3_buffers == [] and all(lp.params_home == "l2" and not lp.row_groups for lp in with_l3.layers)


def assert_stream_invariants(graph, plan):
    """Every pair of layers: no stream slot is read by a layer between another layer's issue and
    its wait, no two copies into one slot are in flight together; slot sizes, L3 image layout."""
    layers = plan.layers
    n = len(layers)
    slots = {b.name: b for b in plan.l2_buffers if b.kind == "l3_stream"}
    weights = {b.name.rsplit(".", 1)[0] for b in plan.l2_buffers if b.kind == "weights"}
    offset = 0
    for k, lp in enumerate(layers):
        if lp.params_home == "l2":
            assert lp.params_slot == -1 and lp.params_issue_before == -1 and lp.params_l3_offset == -1
            assert lp.params_bytes == 0 or lp.name in weights
            continue
        assert lp.name not in weights  # no resident copy
        assert lp.params_bytes == expected_params(graph.layers[k])
        assert lp.params_l3_offset == offset  # image packed in layer order
        offset += lp.params_bytes
        assert 0 <= lp.params_issue_before <= k and lp.params_slot in (0, 1)
        assert slots[f"l3_stream.{lp.params_slot}"].size >= lp.params_bytes
        assert (slots[f"l3_stream.{lp.params_slot}"].first, slots[f"l3_stream.{lp.params_slot}"].last) == (-1, n - 1)
        for m, other in enumerate(layers):
            if m == k or other.params_home != "l3" or other.params_slot != lp.params_slot:
                continue
            assert not lp.params_issue_before <= m < k, (lp.name, other.name)  # the slot is not read in between
            # windows [issue, own index] of one slot's copies are disjoint
            assert other.params_issue_before > k or m < lp.params_issue_before, (lp.name, other.name)
    assert plan.l3_image_bytes == offset
    l3 = sorted(plan.l3_buffers, key=lambda b: b.offset)
    for a, b in zip(l3, l3[1:]):
        assert a.offset + a.size <= b.offset
    assert plan.l3_used == (l3[-1].offset + l3[-1].size if l3 else 0) <= gap8()["l3"]["hyperram_bytes"]


def assert_l2_sound(plan):
    for i, a in enumerate(plan.l2_buffers):
        for b in plan.l2_buffers[i + 1:]:
            if a.first <= b.last and b.first <= a.last:
                assert a.offset + a.size <= b.offset or b.offset + b.size <= a.offset, (a, b)
    assert plan.l2_used <= plan.l2_capacity
    arena_end = max(b.offset + b.size for b in plan.l2_buffers if b.kind != "weights")
    assert arena_end <= plan.l2_arena_bytes
    resident = sum(-(-b.size // 4) * 4 for b in plan.l2_buffers if b.kind == "weights")
    assert plan.l2_used == RESERVE + plan.l2_arena_bytes + resident + plan.l2_tables_bytes


def test_frontnet_streams_params_and_fits():
    graph = frontnet_graph()
    target = gap8()
    with pytest.raises(BudgetError):
        plan_network(graph, target, use_l3=False)
    plan = plan_network(graph, target)
    assert_l2_sound(plan)
    assert_stream_invariants(graph, plan)
    streamed = [lp.name for lp in plan.layers if lp.params_home == "l3"]
    # 35,976 B over: the two largest (148,480 + 74,752 B) only move into equal slots; the third
    # (block2.1.0, 36,864 + 512 B) is the first that frees bytes, and is enough
    assert streamed == ["block2.1.0", "block3.0.0", "block3.1.0"]
    assert plan.l3_image_bytes == 37376 + 74752 + 148480
    assert not any(lp.row_groups for lp in plan.layers)
    assert plan.est["cycles_per_frame"] == sum(lp.est["cycles"] for lp in plan.layers)
    # the issue's <= 2.5 Mcycles goal is a figure bench/bench_l3.py prints, not a test


def test_l3_copy_estimate_hand_timeline():
    """Frontnet streams a = block2.1.0 (index 5), b = block3.0.0 (6), c = block3.1.0 (7); a copy is
    issued right after the previous user of its slot has run (before layer 0 for the first), and
    the bus is idle long before layer 5, so, with a in slot 0 (the slots are interchangeable):
      a0 b0 c0: b and c issued right before themselves -> exposed copy_b + copy_c
      a0 b0 c1: b exposed (issued before 6), c issued before 0 -> copy_b
      a0 b1 c0: c issued after a ran (before 6): copy_c - compute(6)
      a0 b1 c1: c issued before 7 -> copy_c
    all four fit L2 (each frees >= a's 37,376 B); the planner must take the least exposed, which
    is a0 b0 c1 or a0 b1 c0 (the others cost more than one of them whatever the estimates)."""
    graph = frontnet_graph()
    plan = plan_network(graph, gap8())
    base = plan_network(graph, gap8({"l2": "1MiB"}))  # no L3: the compute estimates
    by = {lp.name: lp for lp in plan.layers}
    a, b, c = (by[n] for n in ("block2.1.0", "block3.0.0", "block3.1.0"))
    copy = {lp.name: SETUP + lp.params_bytes / BW for lp in (a, b, c)}
    assert copy[a.name] + copy[c.name] < sum(lp.est["cycles"] for lp in base.layers[:5])  # bus idle by then
    options = {"000": copy[b.name] + copy[c.name], "001": copy[b.name],
               "010": copy[c.name] - base.layers[6].est["cycles"], "011": copy[c.name]}
    best = min(options, key=options.get)
    assert best in ("001", "010")
    slots = "".join(str(lp.params_slot ^ a.params_slot) for lp in (a, b, c))
    assert slots == best
    # 001: b shares a's slot and waits for a (issued before 6); 010: c does (issued before 6)
    exposed, issue = (b, [0, 6, 0]) if best == "001" else (c, [0, 0, 6])
    assert [(lp.params_issue_before) for lp in (a, b, c)] == issue
    assert exposed.l3_est["exposed_cycles"] == round(options[best]) and not exposed.l3_est["hidden"]
    assert exposed.est["cycles"] == base.layers[plan.layers.index(exposed)].est["cycles"] + round(options[best])
    for lp in (a, b, c):
        if lp is not exposed:
            assert lp.l3_est["hidden"] and lp.l3_est["exposed_cycles"] == 0
    for lp in (a, b, c):
        assert lp.l3_est["l3_cycles"] == round(copy[lp.name]) and lp.l3_est["l3_bytes"] == lp.params_bytes
    assert plan.est["cycles_per_frame"] == base.est["cycles_per_frame"] + round(options[best])


@pytest.mark.parametrize("l2", ["512KiB", "480KiB", "440KiB", "400KiB", "300KiB"])
def test_forced_l2_budgets_frontnet(l2):
    graph = frontnet_graph()
    plan = plan_network(graph, gap8({"l2": l2}))
    assert plan.l2_capacity == int(l2[:-3]) * 1024
    assert_l2_sound(plan)
    assert_stream_invariants(graph, plan)
    for lp in plan.layers:
        if lp.row_groups:
            assert_row_groups(graph, plan, graph.layers[[x.name for x in plan.layers].index(lp.name)], lp)


def expected_in_rows(layer, graph, r0, r1):
    """Input rows [a, b) that output rows [r0, r1) read: the window arithmetic, clipped."""
    h_in = graph.in_shape(layer)[0]
    if layer.op in ("linear", "decode"):
        return 0, h_in
    if layer.op == "add":
        return r0, r1
    (kh, _), (sh, _), top = layer.kernel, layer.stride, layer.pad[0]
    return max(0, r0 * sh - top), min(h_in, (r1 - 1) * sh - top + kh)


def assert_row_groups(graph, plan, layer, lp):
    groups = lp.row_groups
    assert [g["tiles"][0] for g in groups[1:]] == [g["tiles"][1] for g in groups[:-1]]  # contiguous, in order
    assert groups[0]["tiles"][0] == 0 and groups[-1]["tiles"][1] == len(lp.tiles)
    assert [g["out_h"][0] for g in groups[1:]] == [g["out_h"][1] for g in groups[:-1]]  # rows cover the output once
    assert groups[0]["out_h"][0] == 0 and groups[-1]["out_h"][1] == graph.out_shape(layer)[0]
    stages = {b.name: b for b in plan.l2_buffers if b.kind == "l3_stage"}
    spilled = {b.name for b in plan.l3_buffers if b.kind == "activation"}
    for g in groups:
        tiles = lp.tiles[g["tiles"][0]:g["tiles"][1]]
        assert all(list(t.out_h) == g["out_h"] for t in tiles)
        assert tuple(g["in_h"]) == expected_in_rows(layer, graph, *g["out_h"])  # halo rows included
        for name in layer.inputs:
            if name in spilled:
                row = graph.tensor(name).nbytes // graph.tensor(name).shape[0]
                assert stages[f"stage.{name}.0"].size >= (g["in_h"][1] - g["in_h"][0]) * row
        if layer.output in spilled:
            row = graph.tensor(layer.output).nbytes // graph.tensor(layer.output).shape[0]
            assert stages[f"stage.{layer.output}.1"].size >= (g["out_h"][1] - g["out_h"][0]) * row


def test_activation_spill_fcnn_300k():
    """FCNN at 300 KiB: its params are tiny, so after streaming them all the largest activation
    (conv1's 160x160x8 output) spills to L3; conv1 and conv2 run in row groups."""
    graph = fcnn_graph()
    plan = plan_network(graph, gap8({"l2": "300KiB"}))
    assert_l2_sound(plan)
    assert_stream_invariants(graph, plan)
    spilled = [b.name for b in plan.l3_buffers if b.kind == "activation"]
    assert spilled == ["conv1"]
    assert "conv1" not in {b.name for b in plan.l2_buffers}  # no arena buffer
    l3 = {b.name: b for b in plan.l3_buffers}
    assert l3["conv1"].size == 160 * 160 * 8 and l3["conv1"].offset >= plan.l3_image_bytes
    users = [i for i, layer in enumerate(graph.layers) if layer.output == "conv1" or "conv1" in layer.inputs]
    assert users == [0, 1]
    for i, (layer, lp) in enumerate(zip(graph.layers, plan.layers)):
        assert bool(lp.row_groups) == (i in users)
        if lp.row_groups:
            assert lp.order == "hwc"
            assert_row_groups(graph, plan, layer, lp)
            assert lp.l3_est["l3_bytes"] >= graph.tensor("conv1").nbytes  # every row moved at least once
    stage = {b.name: b for b in plan.l2_buffers if b.kind == "l3_stage"}
    assert stage["stage.conv1.0"].size == stage["stage.conv1.1"].size
    assert (stage["stage.conv1.0"].first, stage["stage.conv1.0"].last) == (0, 1)


def test_fits_nowhere_errors():
    graph = fcnn_graph()
    # the code reserve and the two 160x160 camera frames (never spilled) alone exceed 110 KiB
    assert RESERVE + 2 * 160 * 160 > 110 * 1024
    with pytest.raises(BudgetError) as err:
        plan_network(graph, gap8({"l2": "110KiB"}))
    msg = str(err.value)
    assert "\n" not in msg and "capacity 112,640 B" in msg and "peak at layer '" in msg
    # a layer whose params alone exceed what a stream slot can get
    g = GraphBuilder("huge_fc", (8, 8, 16))
    g.linear("fc", "input", 600)  # 600 x 1,024 B of weights
    with pytest.raises(BudgetError) as err:
        plan_network(g.build(), gap8())
    msg = str(err.value)
    assert "layer 'fc'" in msg and f"{600 * 1024 + 2 * 4 * 600:,} B in one stream slot" in msg


def test_plan_json_round_trip_with_l3(tmp_path):
    graph = fcnn_graph()
    plan = plan_network(graph, gap8({"l2": "300KiB"}))
    save_plan(plan, tmp_path / "plan.json")
    back = load_plan(tmp_path / "plan.json")
    assert back.to_dict() == plan.to_dict()
    assert back.l3_buffers == plan.l3_buffers and back.layers[0].row_groups == plan.layers[0].row_groups


def test_report_cli_with_l3(monkeypatch, capsys, tmp_path):
    """`report --l2 300KiB` on the FCNN: the L3 line, the L3 columns, JSON/CSV/MD, plot, plan.json."""
    model = tmp_path / "fcnn.q.onnx"
    fcnn_like_graph(0).to_onnx(model)
    out = tmp_path / "out"
    out.mkdir()
    code, text, err = run_cli(monkeypatch, capsys, "report", str(model), "--l2", "300KiB", "--json", str(out / "r.json"),
                              "--csv", str(out / "r.csv"), "--md", str(out / "r.md"), "--plan", str(out / "plan.json"),
                              "--plots", str(out / "plots"))
    assert code == 0, err
    data = json.loads((out / "r.json").read_text())
    plan = load_plan(out / "plan.json")
    l3 = data["l3"]
    assert l3["capacity"] == 8 * 1024 * 1024 and l3["used"] == plan.l3_used > 0
    assert l3["spilled_tensors"] == ["conv1"] and l3["image_bytes"] == plan.l3_image_bytes
    assert l3["traffic_bytes_per_frame"] == sum(lp.l3_est.get("l3_bytes", 0) for lp in plan.layers)
    assert l3["traffic_bytes_per_frame"] >= 2 * 160 * 160 * 8 + plan.l3_image_bytes  # conv1 written and read once
    assert f"{l3['used']:,} B used of 8,388,608 B HyperRAM" in text and "L3 copy" in text and "[ESTIMATE]" in text
    assert "stage.conv1.0" in text and "l3_stream.0" in text
    rows = list(csv.DictReader(io.StringIO((out / "r.csv").read_text())))
    assert [r["params_home"] for r in rows] == [lp.params_home for lp in plan.layers]
    assert [int(r["l3_bytes [B]"]) for r in rows] == [lp.l3_est.get("l3_bytes", 0) for lp in plan.layers]
    assert [int(r["row_groups"]) for r in rows] == [len(lp.row_groups) for lp in plan.layers]
    assert "| params |" in (out / "r.md").read_text()
    assert (out / "plots" / "l2_plan.png").read_bytes()[:4] == b"\x89PNG"


def test_report_without_l3_has_no_l3_columns(monkeypatch, capsys, tmp_path):
    model = tmp_path / "fcnn.q.onnx"
    fcnn_like_graph(0).to_onnx(model)
    code, text, err = run_cli(monkeypatch, capsys, "report", str(model))
    assert code == 0, err
    assert "L3" not in text and "params" not in text.split("\n\n")[-1].splitlines()[0]


def test_target_without_l3_keeps_the_l2_error(tmp_path):
    target = gap8({"l2": "300KiB"})
    del target["l3"]["l3_l2_bytes_per_cycle"]
    with pytest.raises(BudgetError, match=r"B over; target 'gap8' has no L3 to stream from \(field 'l3.l3_l2_bytes_per_cycle'"):
        plan_network(fcnn_graph(), target)
