"""Target description: GAP8 preset, derived tile budget, overrides, byte sizes, and bad values
(exit 2 from the CLI with a one-line message)."""
import json
from importlib import resources

import pytest

from d2d_deploy.targets import TargetError, load_target, parse_bytes
from cli_runner import run_cli


def test_gap8_preset():
    t = load_target()
    assert t["name"] == "gap8" and t["cores"] == 8 and t["double_buffer"] is True
    assert t["l1"]["total_bytes"] == 64000
    assert t["l1"]["tile_budget_bytes"] == 64000 - 3500 - 7 * 1536 == 49748
    assert t["l2"]["total_bytes"] == 512 * 1024 and t["l2"]["code_reserve_bytes"] == 65 * 1024
    assert t["l3"] == {"hyperram_bytes": 8 * 2**20, "flash_bytes": 64 * 2**20, "l3_l2_bytes_per_cycle": 0.5,
                       "transfer_setup_cycles": 400}  # the last two: ASSUMPTIONS (gap8.json notes)
    assert t["op_points"]["low"] == {"fc_mhz": 25, "cluster_mhz": 25, "vdd_v": 1.0}
    assert t["op_points"]["high"] == {"fc_mhz": 250, "cluster_mhz": 175, "vdd_v": 1.2}
    assert t["op_point"] == "high" and t["dma"]["l2_l1_bytes_per_cycle"] == 8


@pytest.mark.parametrize("text, value", [("8k", 8192), ("8K", 8192), ("8KiB", 8192), ("8 kb", 8192),
                                         ("36700", 36700), ("36,700", 36700), ("0.5MiB", 524288),
                                         ("512KiB", 524288), (4096, 4096), ("1M", 2**20)])
def test_parse_bytes(text, value):
    assert parse_bytes(text) == value


@pytest.mark.parametrize("text", ["8x", "-1", "0", "1.3", "", "k", "8 KiBs", True])
def test_parse_bytes_rejects(text):
    with pytest.raises(ValueError):
        parse_bytes(text)


def test_overrides():
    t = load_target("gap8", {"l1": "8k", "l2": "256KiB", "cores": 2, "double_buffer": False, "op_point": "low"})
    assert t["l1"]["tile_budget_bytes"] == 8192 and t["l2"]["total_bytes"] == 262144
    assert t["cores"] == 2 and t["double_buffer"] is False and t["op_point"] == "low"
    assert t["overrides"]["l1"] == "8k"
    # fewer cores need fewer stacks: the default tile budget grows
    assert load_target("gap8", {"cores": 4})["l1"]["tile_budget_bytes"] == 64000 - 3500 - 3 * 1536
    assert load_target("gap8", {"l1": None})["l1"]["tile_budget_bytes"] == 49748


@pytest.mark.parametrize("overrides, option", [({"cores": 9}, "--cores"), ({"cores": 0}, "--cores"),
                                               ({"l1": "50000"}, "--l1"), ({"l2": "64KiB"}, "--l2"),
                                               ({"op_point": "turbo"}, "--op-point")])
def test_bad_overrides(overrides, option):
    with pytest.raises(TargetError) as err:
        load_target("gap8", overrides)
    assert err.value.option == option and "\n" not in str(err.value)


def test_target_from_file_and_bad_files(tmp_path):
    raw = json.loads(resources.files("d2d_deploy.targets").joinpath("gap8.json").read_text())
    raw["name"], raw["l2"]["total_bytes"] = "gap8-big", 1 << 20
    path = tmp_path / "big.json"
    path.write_text(json.dumps(raw))
    assert load_target(str(path))["l2"]["total_bytes"] == 1 << 20
    bad = tmp_path / "bad.json"
    bad.write_text("{ not json")
    with pytest.raises(TargetError, match="bad.json.*not valid JSON"):
        load_target(str(bad))
    del raw["dma"]
    path.write_text(json.dumps(raw))
    with pytest.raises(TargetError, match="field 'dma'"):
        load_target(str(path))
    with pytest.raises(TargetError, match="unknown target 'nosuch'"):
        load_target("nosuch")


@pytest.mark.parametrize("edit, field", [(lambda f: f["conv_scale"].pop("scalar"), "cost_fit.conv_scale.scalar"),
                                         (lambda f: f["conv_per_tile_cycles"].update(simd="many"), "cost_fit.conv_per_tile_cycles.simd"),
                                         (lambda f: f.pop("conv_scale"), "cost_fit.conv_scale.plane"),
                                         (lambda f: f["op_scale"].pop("decode"), "cost_fit.op_scale.decode"),
                                         (lambda f: f.pop("op_per_layer_cycles"), "cost_fit.op_per_layer_cycles"),
                                         (lambda f: f.update(dma_scale=-1), "cost_fit.dma_scale")])
def test_incomplete_cost_fit_names_the_field(tmp_path, edit, field):
    raw = json.loads(resources.files("d2d_deploy.targets").joinpath("gap8.json").read_text())
    edit(raw["cost_fit"])
    path = tmp_path / "fit.json"
    path.write_text(json.dumps(raw))
    with pytest.raises(TargetError, match=f"fit.json': field '{field}' missing or not a number"):
        load_target(str(path))


@pytest.mark.parametrize("args, needle", [(["--l1", "8x"], "--l1"), (["--cores", "9"], "--cores"),
                                          (["--op-point", "turbo"], "--op-point"), (["--l2", "1k"], "--l2"),
                                          (["--target", "nosuch"], "--target"), (["--cores", "two"], "--cores")])
def test_cli_bad_values_exit_2(monkeypatch, capsys, args, needle):
    code, out, err = run_cli(monkeypatch, capsys, "report", "missing.onnx", *args)
    assert code == 2 and needle in err and "Traceback" not in err
