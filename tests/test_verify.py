"""`verify`: per-layer comparison, chunked runs, frames from a dataset (centre crop), the CLI's
`Errors: 0 out of M` lines, exit 0 / 1 (first mismatch) / 2, and the backend registry."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import onnx
import pytest
from onnx import numpy_helper

from d2d_deploy import sim, verify
from d2d_deploy.errors import DataError, UnsupportedError
from d2d_deploy.onnx_io import read_onnx, write_onnx
from random_graphs import GraphBuilder, fcnn_like_graph, random_graph
from cli_runner import run_cli


@pytest.fixture(scope="module")
def small_fcnn(tmp_path_factory):
    graph = fcnn_like_graph(seed=3, input_size=48)
    path = tmp_path_factory.mktemp("verify") / "fcnn48.q.onnx"
    write_onnx(graph, path)
    return graph, path


def corrupt_weight(path: Path, out: Path, layer: str) -> tuple[int, ...]:
    """Negate the largest-magnitude weight of `layer` (OIHW index returned)."""
    model = onnx.load(path)
    for t in model.graph.initializer:
        if t.name == f"{layer}/weight":
            w = numpy_helper.to_array(t).copy()
            index = np.unravel_index(np.argmax(np.abs(w.astype(int))), w.shape)
            w[index] = -w[index]
            t.CopyFrom(numpy_helper.from_array(w, t.name))
    onnx.save(model, out)
    return index


# ---------------------------------------------------------------------------------------------
def test_compare_counts_and_locates_a_single_error():
    graph = random_graph("linear", 0)
    images = np.zeros((3, 37, 53, 3), np.uint8)
    expected = sim.simulate(graph, images)
    actual = {k: v.copy() for k, v in expected.items()}
    actual["conv2"][1, 2, 3, 1] += 1
    report = verify.compare(graph, expected, actual)
    rows = {r.layer: r for r in report.layers}
    assert not report.ok and report.first_bad.layer == "conv2"
    assert rows["conv2"].errors == 1 and rows["conv1"].errors == 0 and rows["fc2"].errors == 0
    assert rows["conv1"].elements == 3 * 19 * 27 * 5  # elements x frames
    assert rows["fc1"].elements == 3 * 10
    m = rows["conv2"].first_mismatch
    assert (m.frame, m.index, m.actual - m.expected) == (1, {"h": 2, "w": 3, "c": 1}, 1)
    assert "layer conv2 (tensor conv2), frame 1, index (h=2, w=3, c=1)" in report.mismatch_line()
    assert report.render()[:2] == ["conv1: Errors: 0 out of 7695", "conv2: Errors: 1 out of 1680"]  # 3 x 10 x 14 x 4
    assert report.to_json()["total_errors"] == 1


def test_compare_decode_index_and_missing_tensor():
    graph = random_graph("decode", 0)
    images = np.random.default_rng(0).integers(0, 256, (2, 20, 20, 4)).astype(np.uint8)
    expected = sim.simulate(graph, images)
    actual = {k: v.copy() for k, v in expected.items()}
    actual["decode"][1, 2] -= 7
    report = verify.compare(graph, expected, actual)
    assert report.first_bad.first_mismatch.index == {"k": 2} and "(d_mm)" in report.mismatch_line()
    del actual["head"]
    with pytest.raises(verify.VerificationError, match="no tensor 'head'"):
        verify.compare(graph, expected, actual)


def test_chunked_run_reports_the_global_frame_index():
    graph = random_graph("pointwise", 1)
    images = np.random.default_rng(1).integers(0, 256, (5, 37, 53, 3)).astype(np.uint8)

    def off_by_one_on_frame_3(g, chunk, options):
        out = sim.simulate(g, chunk)
        if options["seen"] + len(chunk) > 3:  # the chunk holding global frame 3
            out["pw2"][3 - options["seen"], 0, 0, 0] += 1
        options["seen"] += len(chunk)
        return out

    report = verify.run_verification(graph, images, off_by_one_on_frame_3, {"seen": 0}, chunk_frames=2)
    assert report.frames == 5 and report.first_bad.first_mismatch.frame == 3
    assert {r.layer: r.elements for r in report.layers}["pw2"] == 5 * 19 * 27 * 5


def test_verify_backend_catches_a_corrupted_weight(small_fcnn, tmp_path):
    graph, path = small_fcnn
    bad = tmp_path / "bad.onnx"
    corrupt_weight(path, bad, "conv2")
    images = verify.load_frames(graph, 2, seed=5)
    outputs = verify.run_onnxruntime(read_onnx(bad), images, {"onnx_path": str(bad)})
    report = verify.verify_backend(graph, images, outputs)
    assert not report.ok
    rows = {r.layer: r for r in report.layers}
    assert rows["conv1"].errors == 0 and rows["conv2"].errors > 0 and report.first_bad.layer == "conv2"
    # the same outputs against the corrupted graph itself agree: the reference must be the original
    assert verify.verify_backend(read_onnx(bad), images, outputs).ok


# ---------------------------------------------------------------------------------------------
def test_cli_verify_ok_prints_every_layer_and_writes_json(small_fcnn, tmp_path, monkeypatch, capsys):
    graph, path = small_fcnn
    out_json = tmp_path / "verify.json"
    code, out, err = run_cli(monkeypatch, capsys, *["verify", str(path), "--backend", "onnx", "--inputs", "3", "--seed", "4", "--json", str(out_json)])
    assert code == 0, err
    for layer in graph.layers:
        shape = graph.tensor(layer.output).shape
        assert f"{layer.name}: Errors: 0 out of {3 * int(np.prod(shape))}" in out.splitlines()
    assert "conv1: Errors: 0 out of 55296" in out  # 48 * 48 * 8 * 3
    data = json.loads(out_json.read_text())
    assert data["ok"] and data["frames"] == 3 and data["total_errors"] == 0 and data["backend"] == "onnx"
    assert [r["layer"] for r in data["layers"]] == [l.name for l in graph.layers]


def test_cli_verify_mismatch_exits_1_with_the_first_bad_layer(small_fcnn, tmp_path, monkeypatch, capsys):
    """The CLI simulates the (good) file; a test backend runs onnxruntime on a corrupted copy."""
    graph, path = small_fcnn
    bad = tmp_path / "bad.onnx"
    corrupt_weight(path, bad, "conv3")
    monkeypatch.setitem(verify.BACKENDS, "corrupted_onnx",
                        lambda g, images, options: verify.run_onnxruntime(g, images, {"onnx_path": str(bad)}))
    out_json = tmp_path / "v.json"
    code, out, err = run_cli(monkeypatch, capsys, *["verify", str(path), "--backend", "corrupted_onnx", "--inputs", "2", "--json", str(out_json)])
    assert code == 1
    assert "conv1: Errors: 0 out of" in out and "conv2: Errors: 0 out of" in out
    assert "conv3: Errors: 0 out of" not in out
    line = err.strip().splitlines()[-1]
    assert line.startswith("MISMATCH: first mismatch: layer conv3 (tensor conv3), frame ") and "actual" in line and "expected" in line
    assert json.loads(out_json.read_text())["ok"] is False


def test_cli_unknown_backend_and_bad_inputs_exit_2(small_fcnn, monkeypatch, capsys):
    _, path = small_fcnn
    code, _, err = run_cli(monkeypatch, capsys, *["verify", str(path), "--backend", "gpu"])
    assert code == 2 and "Invalid value for '--backend': 'gpu' is not one of " in err  # --help lists the choices
    assert "'onnx'" in err
    with pytest.raises(UnsupportedError, match="backend 'gpu' is not available"):  # the API says it too
        verify.get_backend("gpu")
    code, _, err = run_cli(monkeypatch, capsys, *["verify", str(path), "--inputs", "0"])
    assert code == 2


# ---------------------------------------------------------------------------------------------
def write_dataset(path, images):
    from d2d_drone.data import D2DDataset, save_dataset

    n = len(images)
    save_dataset(D2DDataset(image=images, proj_u=np.zeros(n, np.float32), proj_v=np.zeros(n, np.float32),
                            distance=np.ones(n, np.float32), pose_rel=np.zeros((n, 4), np.float32),
                            led_status=np.zeros(n, np.uint8), split=np.full(n, 2, np.uint8), attrs={}), path)


def test_center_crop_offsets():
    frames = (np.arange(7)[None, :, None] * 10 + np.arange(9)[None, None, :]).repeat(2, axis=0)
    crop = verify.center_crop(frames, 4, 6, "x")
    assert crop[0, 0, 0] == 10 * 1 + 1 and crop.shape == (2, 4, 6)  # (7-4)//2 = 1, (9-6)//2 = 1
    with pytest.raises(DataError, match="x: frames are 7x9 pixels, cannot be cropped to the graph input 8x6"):
        verify.center_crop(frames, 8, 6, "x")


def test_frames_from_a_dataset_are_centre_cropped(tmp_path, monkeypatch, capsys):
    """Frontnet-style 96x160 input from 160x160 frames: rows 32..127."""
    images = np.random.default_rng(0).integers(0, 256, (4, 160, 160)).astype(np.uint8)
    data = tmp_path / "test.h5"
    write_dataset(data, images)
    b = GraphBuilder("frontnet_like", (96, 160, 1), seed=0)
    graph = b.build([b.conv("conv1", b.input, 4, stride=(2, 2))], {"input_scale": 1 / 255})
    frames = verify.load_frames(graph, 3, data=str(data))
    assert frames.shape == (3, 96, 160, 1) and np.array_equal(frames[..., 0], images[:3, 32:128, :])
    model = tmp_path / "frontnet_like.onnx"
    write_onnx(graph, model)
    code, out, err = run_cli(monkeypatch, capsys, *["verify", str(model), "--inputs", "4", "--data", str(data)])
    assert code == 0 and "conv1: Errors: 0 out of 61440" in out, err  # 48 * 80 * 4 * 4
    code, _, err = run_cli(monkeypatch, capsys, *["verify", str(model), "--inputs", "5", "--data", str(data)])
    assert code == 2 and "has 4 frames, 5 requested" in err
    b = GraphBuilder("too_big", (161, 160, 1), seed=0)
    big = tmp_path / "big.onnx"
    write_onnx(b.build([b.conv("conv1", b.input, 2, kernel=(1, 1))], {}), big)
    code, _, err = run_cli(monkeypatch, capsys, *["verify", str(big), "--inputs", "1", "--data", str(data)])
    assert code == 2 and err.strip().splitlines() == [f"error: {data}: frames are 160x160 pixels, cannot be cropped to the graph input 161x160"]


def test_console_script_end_to_end(small_fcnn):
    _, path = small_fcnn
    exe = Path(sys.executable).with_name("d2d-deploy")
    result = subprocess.run([str(exe), "verify", str(path), "--inputs", "2"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "decode: Errors: 0 out of 8" in result.stdout


def test_cli_refuses_a_model_that_can_overflow_int32_as_a_model_error(tmp_path, monkeypatch, capsys):
    graph = random_graph("conv3x3_s1", 0)
    graph.layer("conv1").kappa = np.full(5, 2**31 - 1, np.int32)
    path = tmp_path / "overflow.onnx"
    write_onnx(graph, path)
    code, _, err = run_cli(monkeypatch, capsys, *["verify", str(path), "--inputs", "1"])
    assert code == 2 and err.strip().startswith(f"error: {path}: layer 'conv1': channel 0: |kappa| * max|acc|")
