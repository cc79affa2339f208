"""`d2d-deploy report` and the report data: JSON keys, the FCNN fitting L2 with lower bound and
achieved peak printed, plan.json round trip, exit 2 with no outputs when over budget."""
import json
import subprocess
import sys

import pytest

from d2d_deploy.planner.plan import PlanFormatError, load_plan, plan_network, save_plan
from d2d_deploy.planner.report import build_report, render_csv, render_markdown, render_text
from d2d_deploy.targets import load_target
from planner_graphs import fcnn_graph, residual_graph
from test_planner_target import run_cli


@pytest.fixture(scope="module")
def fcnn_onnx(tmp_path_factory):
    from random_graphs import fcnn_like_graph

    path = tmp_path_factory.mktemp("model") / "fcnn.q.onnx"
    fcnn_like_graph(0).to_onnx(path)
    return path


def test_report_data_keys_and_values():
    graph = fcnn_graph()
    plan = plan_network(graph, load_target("gap8", {}))
    data = build_report(graph, plan)
    for key in ("target", "total_macs", "weights_bytes", "l1", "l2", "est", "layers"):
        assert key in data
    assert {"capacity", "used", "lower_bound"} <= set(data["l2"]) and "capacity" in data["l1"]
    assert {"cycles_per_frame", "fps"} <= set(data["est"])
    for row in data["layers"]:
        assert {"name", "op", "macs", "tile", "n_tiles", "l1_bytes", "est_cycles"} <= set(row)
    assert data["total_macs"] == 9_664_000 and data["l1"]["capacity"] == 49748
    assert [r["name"] for r in data["layers"]] == [layer.name for layer in graph.layers]
    assert data["l2"]["capacity"] == 524288 and data["l2"]["lower_bound"] <= data["l2"]["used"] <= 524288
    assert data["est"]["reference"]["cycles_per_frame"] == 4_400_000
    json.dumps(data)  # plain data
    assert build_report(residual_graph(), plan_network(residual_graph(), load_target()))["est"]["reference"] is None


def test_renderings_have_units_and_separators():
    graph = fcnn_graph()
    data = build_report(graph, plan_network(graph, load_target("gap8", {})))
    text = render_text(data)
    lb, used = data["l2"]["lower_bound"], data["l2"]["used"]
    assert f"{used:,} B used of 524,288 B" in text and f"lower bound {lb:,} B" in text
    assert "9,664,000 MAC" in text and "cycles/frame" in text and "frames/s" in text and "ESTIMATE" in text
    assert "4,400,000 cycles/frame measured" in text and "49,748 B" in text
    for layer in graph.layers:
        assert layer.name in text
    md = render_markdown(data)
    assert md.count("\n| ") >= len(graph.layers) + 1 and "ESTIMATE" in md
    rows = render_csv(data).splitlines()
    assert rows[0].startswith("name,op,") and "est_cycles [cycles]" in rows[0] and len(rows) == len(graph.layers) + 1


def test_plan_json_round_trip(tmp_path):
    graph = fcnn_graph()
    plan = plan_network(graph, load_target("gap8", {"l1": "8k"}))
    save_plan(plan, tmp_path / "plan.json")
    back = load_plan(tmp_path / "plan.json")
    assert back == plan
    assert isinstance(back.layers[0].tiles[0].out_h, tuple) and isinstance(back.layers[0].tile_shape, tuple)
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(PlanFormatError, match="bad.json"):
        load_plan(tmp_path / "bad.json")
    (tmp_path / "other.json").write_text('{"format": "something"}')
    with pytest.raises(PlanFormatError, match="not a d2d_deploy plan"):
        load_plan(tmp_path / "other.json")
    with pytest.raises(PlanFormatError, match="no such file"):
        load_plan(tmp_path / "missing.json")


def test_report_cli_on_fcnn_onnx(monkeypatch, capsys, tmp_path, fcnn_onnx):
    out = tmp_path / "out"
    out.mkdir()
    code, text, err = run_cli(monkeypatch, capsys, "report", str(fcnn_onnx), "--json", str(out / "r.json"),
                              "--csv", str(out / "r.csv"), "--md", str(out / "r.md"), "--plan", str(out / "plan.json"),
                              "--plots", str(out / "plots"))
    assert code == 0, err
    data = json.loads((out / "r.json").read_text())
    assert data["l2"]["used"] <= data["l2"]["capacity"]
    assert f"lower bound {data['l2']['lower_bound']:,} B" in text and f"{data['l2']['used']:,} B used" in text
    assert load_plan(out / "plan.json").layers[0].name == data["layers"][0]["name"]
    for png in ("l2_plan.png", "est_cycles.png"):
        assert (out / "plots" / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in out.iterdir()) == ["plan.json", "plots", "r.csv", "r.json", "r.md"]  # no temp files


def test_report_cli_over_budget_exits_2_and_writes_nothing(monkeypatch, capsys, tmp_path, fcnn_onnx):
    code, text, err = run_cli(monkeypatch, capsys, "report", str(fcnn_onnx), "--l2", "110KiB",  # even with L3
                              "--json", str(tmp_path / "r.json"), "--plan", str(tmp_path / "plan.json"))
    assert code == 2 and err.startswith("error: network needs") and "B over" in err and err.count("\n") == 1
    assert list(tmp_path.iterdir()) == []
    code, text, err = run_cli(monkeypatch, capsys, "report", str(fcnn_onnx), "--l1", "1k")
    assert code == 2 and err.startswith("error: L1 tile budget 1,024 B is too small") and "layer '" in err and "of L1" in err


def test_report_path_does_not_import_torch():
    code = ("import sys; import d2d_deploy.commands.report, d2d_deploy.planner.plan, d2d_deploy.planner.report; "
            "from d2d_deploy.onnx_io import read_onnx; assert 'torch' not in sys.modules, 'torch imported'")
    subprocess.run([sys.executable, "-c", code], check=True)
