import torch
from click.testing import CliRunner

from d2d_deploy.cli import cli
from d2d_drone.models import FCNN, Frontnet, build_model, count_macs, count_params, decode_maps


def test_fcnn_macs_and_params_match_the_reconstruction_table():
    model = FCNN()
    rows = count_macs(model)
    # The table: 1,843,200 + 3,686,400 + 1,843,200 + 1,843,200 + 409,600 + 38,400.
    assert [r["macs"] for r in rows] == [1843200, 3686400, 1843200, 1843200, 409600, 38400]
    assert sum(r["macs"] for r in rows) == 9_664_000
    assert count_params(model)["conv_weights"] == 7528
    assert model(torch.zeros(2, 1, 160, 160)).shape == (2, 3, 20, 20)


def test_frontnet_shapes():
    model = Frontnet()
    assert model(torch.zeros(2, 1, 96, 160)).shape == (2, 4)
    assert model.fc.in_features == 1920
    assert model.crop(torch.zeros(1, 1, 160, 160)).shape == (1, 1, 96, 160)


def test_width_multiplier_and_input_size_are_config():
    model = build_model("fcnn", {"width": 0.5, "input_size": 96})
    assert model(torch.zeros(1, 1, 96, 96)).shape == (1, 3, 12, 12)
    assert model.conv5.out_channels == 16


def test_decode_barycenter_on_known_maps():
    logits = torch.full((1, 3, 20, 20), -30.0)  # sigmoid ~ 0 everywhere
    logits[0, 0, 5, 10] = 30.0  # one hot cell: row 5, column 10
    logits[0, 1] = 0.0  # depth sigmoid 0.5 -> 2.5 m with d_max 5
    logits[0, 2, 5, 10] = 30.0  # LED on at the target cell
    out = decode_maps(logits, d_max=5.0)
    assert abs(out["u"].item() - (8 * 10 + 3.5)) < 1e-3
    assert abs(out["v"].item() - (8 * 5 + 3.5)) < 1e-3
    assert abs(out["d"].item() - 2.5) < 1e-4
    assert out["led"].item() > 0.999


def test_decode_barycenter_of_two_equal_cells_is_their_midpoint():
    logits = torch.full((1, 3, 20, 20), -40.0)
    logits[0, 0, 2, 2] = 40.0
    logits[0, 0, 4, 6] = 40.0
    out = decode_maps(logits)
    assert abs(out["u"].item() - (8 * 4 + 3.5)) < 1e-3
    assert abs(out["v"].item() - (8 * 3 + 3.5)) < 1e-3


def test_info_command_prints_totals():
    result = CliRunner().invoke(cli, ["info", "--arch", "fcnn"])
    assert result.exit_code == 0
    assert "9,664,000 MAC" in result.output and "7,528 conv weights" in result.output
