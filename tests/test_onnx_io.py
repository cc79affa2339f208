"""Integer ONNX: write -> read gives the identical IntGraph; onnxruntime on the file equals the
simulator on every layer (rung 3); the encoding uses integer ops only; the reader refuses
corrupted, truncated, foreign and inconsistent files with one line (exit 2 via the CLI)."""
import json
import warnings

import numpy as np
import onnx
import onnxruntime as ort
import pytest
from onnx import helper, numpy_helper

from d2d_deploy import __version__, sim
from d2d_deploy.errors import OnnxFormatError
from d2d_deploy.ir import IntGraph
from d2d_deploy.onnx_io import INTEGER_OPS, read_onnx, value_info, write_onnx
from d2d_deploy.onnx_io.metadata import from_jsonable, to_jsonable
from random_graphs import KINDS, GraphBuilder, assert_graphs_equal, fcnn_like_graph, random_graph, test_images
from cli_runner import run_cli

GRAPHS = [(kind, seed) for kind in KINDS for seed in (0, 1, 2)] + [("fcnn", 0), ("fcnn", 1)]


def make_graph(kind, seed):
    return fcnn_like_graph(seed) if kind == "fcnn" else random_graph(kind, seed)


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """(graph, path) per graph kind/seed, written once."""
    root = tmp_path_factory.mktemp("onnx")
    out = {}
    for kind, seed in GRAPHS:
        graph = make_graph(kind, seed)
        path = root / f"{kind}_{seed}.onnx"
        write_onnx(graph, path)
        out[(kind, seed)] = (graph, path)
    return out


def ort_all_tensors(path, graph, images, optimization=ort.GraphOptimizationLevel.ORT_ENABLE_ALL):
    """onnxruntime on the file with every IntGraph tensor as an output; HWC int64 like the simulator."""
    model = onnx.load(path)
    have = {o.name for o in model.graph.output}
    model.graph.output.extend(value_info(graph, t) for t in graph.tensors if t != graph.input and t not in have)
    options = ort.SessionOptions()
    options.graph_optimization_level = optimization
    options.intra_op_num_threads = 1
    session = ort.InferenceSession(model.SerializeToString(), options, providers=["CPUExecutionProvider"])
    names = [o.name for o in session.get_outputs()]
    results = {n: [] for n in names}
    for frame in images:
        for n, v in zip(names, session.run(None, {graph.input: np.ascontiguousarray(frame.transpose(2, 0, 1)[None])})):
            results[n].append(v[0].transpose(1, 2, 0) if v.ndim == 4 else v[0])
    return {n: np.stack(v).astype(np.int64) for n, v in results.items()}


# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind,seed", GRAPHS)
def test_round_trip_gives_the_identical_graph(written, kind, seed):
    graph, path = written[(kind, seed)]
    back = read_onnx(path)
    assert_graphs_equal(graph, make_graph(kind, seed))  # the builder is deterministic
    assert_graphs_equal(graph, back)
    for layer in back.layers:
        for field, dtype in (("weight", np.int8), ("kappa", np.int32), ("kappa2", np.int32), ("lambda_", np.int32), ("lut", np.uint8)):
            if getattr(layer, field) is not None:
                assert getattr(layer, field).dtype == dtype, (layer.name, field)


@pytest.mark.parametrize("kind,seed", GRAPHS)
def test_rung3_onnxruntime_equals_simulator_on_every_layer(written, kind, seed):
    graph, path = written[(kind, seed)]
    shape = graph.tensor(graph.input).shape
    for label, images in test_images(shape, n_random=2 if kind != "fcnn" else 1, seed=seed).items():
        want = sim.simulate(graph, images)
        got = ort_all_tensors(path, graph, images)
        assert set(got) == set(graph.tensors) - {graph.input}
        for layer in graph.layers:
            wrong = np.argwhere(got[layer.output] != want[layer.output])
            assert wrong.size == 0, f"{kind}/{seed}/{label}: layer {layer.name}, first at {wrong[0].tolist()}"


def test_rung3_without_onnxruntime_optimizations(written):
    for kind in ("int8_act", "decode", "add", "linear"):
        graph, path = written[(kind, 0)]
        images = test_images(graph.tensor(graph.input).shape, seed=3)["random"]
        got = ort_all_tensors(path, graph, images, ort.GraphOptimizationLevel.ORT_DISABLE_ALL)
        want = sim.simulate(graph, images)
        for layer in graph.layers:
            assert np.array_equal(got[layer.output], want[layer.output]), (kind, layer.name)


def test_linear_layer_is_exact_where_int16_pair_sums_would_saturate(tmp_path):
    """255 x 127 products: a pair of them (64,770) passes int16. onnxruntime's uint8 x int8
    MatMulInteger saturates there on AVX2 CPUs without VNNI; the linear encoding must not."""
    b = GraphBuilder("saturating_linear", (3, 3, 8), seed=0)
    b.weights = lambda shape: np.where(np.arange(np.prod(shape)).reshape(shape) % 5 == 4, -128, 127).astype(np.int8)
    b.linear("fc", b.input, 6, dtype="int8", relu=False)
    graph = IntGraph(b.name, b.input, ["fc"], b.tensors, b.layers)
    write_onnx(graph, tmp_path / "fc.onnx")
    images = test_images((3, 3, 8))
    for label in ("full", "random"):
        want = sim.simulate(graph, images[label])["fc"]
        got = ort_all_tensors(tmp_path / "fc.onnx", graph, images[label])["fc"]
        assert np.array_equal(got, want), f"{label}: onnxruntime {got.ravel()[:6]}, simulator {want.ravel()[:6]}"


def test_decode_empty_position_map_falls_back_to_the_map_centre_in_onnxruntime():
    """All P = 0 (S == 0): uniform weights, so (u, v) is the map centre; force it by a zero LUT."""
    graph = random_graph("decode", 0)
    layer = graph.layer("decode")
    layer.lut[0, :] = 0
    h, w, _ = graph.in_shape(layer)
    cell = layer.attrs["cell_px"]
    images = test_images(graph.tensor(graph.input).shape)["random"]
    from d2d_deploy.verify import run_onnxruntime

    got = run_onnxruntime(graph, images, {})
    want_u, want_v = (w * cell - 1) * 128, (h * cell - 1) * 128  # centre pixel (n*cell - 1)/2, times 256
    assert np.all(got["decode"][:, 0] == want_u) and np.all(got["decode"][:, 1] == want_v)
    assert np.array_equal(got["decode"], sim.simulate(graph, images)["decode"])


def test_encoding_is_integer_only_and_readable(written):
    graph, path = written[("int8_act", 0)]
    model = onnx.load(path)
    onnx.checker.check_model(model, full_check=True)
    assert model.ir_version == 8 and [(o.domain, o.version) for o in model.opset_import] == [("", 17)]
    ops = {n.op_type for n in model.graph.node}
    assert ops <= INTEGER_OPS
    assert not ops & {"Conv", "BitShift", "QLinearConv", "QuantizeLinear", "DequantizeLinear", "MatMul", "Gemm"}
    inferred = onnx.shape_inference.infer_shapes(model, strict_mode=True)
    integer = {onnx.TensorProto.UINT8, onnx.TensorProto.INT8, onnx.TensorProto.INT32, onnx.TensorProto.INT64}
    for v in [*inferred.graph.value_info, *inferred.graph.input, *inferred.graph.output]:
        assert v.type.tensor_type.elem_type in integer, v.name
    for t in model.graph.initializer:
        assert t.data_type in integer, t.name
    layer_names = {l.name for l in graph.layers}
    assert all(n.name.rsplit("/", 1)[0] in layer_names for n in model.graph.node)
    produced = {o for n in model.graph.node for o in n.output}
    assert set(graph.tensors) - {graph.input} <= produced  # each layer's result carries its tensor name
    props = {p.key: p.value for p in model.metadata_props}
    assert props["d2d_deploy.version"] == __version__
    assert float(props["input_scale"]) == 1 / 255
    assert model.graph.input[0].type.tensor_type.elem_type == onnx.TensorProto.UINT8
    assert [d.dim_value for d in model.graph.input[0].type.tensor_type.shape.dim] == [1, 3, 37, 53]
    # the floor correction is emitted exactly for the signed outputs
    for layer in graph.layers:
        has_mod = any(n.op_type == "Mod" and n.name.startswith(layer.name + "/") for n in model.graph.node)
        assert has_mod == (layer.op != "maxpool" and layer.out_lo < 0), layer.name


def test_decode_output_and_props(written):
    _, path = written[("fcnn", 0)]
    model = onnx.load(path)
    out = model.graph.output[0]
    assert out.name == "decode" and out.type.tensor_type.elem_type == onnx.TensorProto.INT32
    assert [d.dim_value for d in out.type.tensor_type.shape.dim] == [1, 4]
    decoding = json.loads({p.key: p.value for p in model.metadata_props}["output_decoding"])
    assert decoding["decode"]["fields"] == ["u_q8", "v_q8", "d_mm", "led_u8"] and decoding["decode"]["cell_px"] == 8


def test_metadata_values_round_trip_with_their_types():
    value = {"a": (1, (2, 3)), "b": [1, [2.5, None]], "c": np.int64(7), "d": np.array([[1, 2]], np.int16),
             "e": 0.1 + 0.2, "f": {"g": True, "h": "x"}}
    back = from_jsonable(json.loads(json.dumps(to_jsonable(value))))
    assert back["a"] == (1, (2, 3)) and isinstance(back["a"][1], tuple)
    assert back["b"] == [1, [2.5, None]] and back["c"] == 7 and back["e"] == 0.1 + 0.2
    assert back["d"].dtype == np.int16 and back["d"].tolist() == [[1, 2]] and back["f"] == {"g": True, "h": "x"}
    with pytest.raises(ValueError, match="cannot be stored"):
        to_jsonable({"x": object()})


def test_writer_refuses_an_invalid_graph_and_writes_nothing(tmp_path):
    graph = random_graph("conv3x3_s1", 0)
    graph.layer("conv2").weight = graph.layer("conv2").weight[:, :, :, :2]
    with pytest.raises(ValueError, match="conv2.*weight has shape"):
        write_onnx(graph, tmp_path / "bad.onnx")
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------------------------
# reader errors, through the CLI: exit 2 and one line naming the file
def assert_one_line_error(code, err, path, fragment):
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith(f"error: {path}"), err
    assert fragment in lines[0], lines[0]


def test_missing_file(tmp_path, monkeypatch, capsys):
    path = tmp_path / "nope.onnx"
    assert_one_line_error(*run_cli(monkeypatch, capsys, *["verify", str(path)])[::2], path, "no such file")


def test_corrupted_and_truncated_files(written, tmp_path, monkeypatch, capsys):
    _, good = written[("conv3x3_s1", 0)]
    data = good.read_bytes()
    garbage = tmp_path / "garbage.onnx"
    garbage.write_bytes(np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    assert_one_line_error(*run_cli(monkeypatch, capsys, *["verify", str(garbage)])[::2], garbage, "corrupted")
    for cut in (1, 100, len(data) // 3, len(data) // 2, len(data) - 300, len(data) - 1):
        truncated = tmp_path / f"truncated_{cut}.onnx"
        truncated.write_bytes(data[:cut])
        code, _, err = run_cli(monkeypatch, capsys, *["verify", str(truncated)])
        assert_one_line_error(code, err, truncated, "")
        assert any(word in err for word in ("truncated", "corrupted", "inconsistent")), err
    empty = tmp_path / "empty.onnx"
    empty.write_bytes(b"")
    assert_one_line_error(*run_cli(monkeypatch, capsys, *["verify", str(empty)])[::2], empty, "empty")


def test_float_torch_export_is_refused(tmp_path, monkeypatch, capsys):
    import torch

    path = tmp_path / "model.onnx"
    model = torch.nn.Sequential(torch.nn.Conv2d(1, 2, 3), torch.nn.ReLU())
    with warnings.catch_warnings():  # the legacy exporter warns that it is deprecated
        warnings.simplefilter("ignore")
        torch.onnx.export(model, (torch.zeros(1, 1, 8, 8),), str(path), dynamo=False)
    node = onnx.load(path).graph.node[0]
    code, _, err = run_cli(monkeypatch, capsys, *["verify", str(path)])
    assert_one_line_error(code, err, path, f"node '{node.name}' (Conv) is not an integer op; "
                                           "expected an integer graph written by d2d-deploy quantize")


def test_integer_onnx_without_our_metadata_is_refused(tmp_path):
    path = tmp_path / "plain.onnx"
    node = helper.make_node("Add", ["x", "one"], ["y"], name="add")
    graph = helper.make_graph([node], "g", [helper.make_tensor_value_info("x", onnx.TensorProto.INT64, [1])],
                              [helper.make_tensor_value_info("y", onnx.TensorProto.INT64, [1])],
                              [numpy_helper.from_array(np.array([1], np.int64), "one")])
    onnx.save(helper.make_model(graph), path)
    with pytest.raises(OnnxFormatError, match="no 'd2d_deploy.graph' in metadata_props"):
        read_onnx(path)


def edited(path, tmp_path, edit, name):
    model = onnx.load(path)
    edit(model)
    out = tmp_path / name
    onnx.save(model, out)
    return out


def set_prop(model, key, change):
    for p in model.metadata_props:
        if p.key == key:
            p.value = change(p.value)


def test_inconsistent_metadata_and_constants_are_refused(written, tmp_path, monkeypatch, capsys):
    _, good = written[("int8_act", 0)]

    def shift_plus_one(text):
        doc = json.loads(text)
        doc["layers"][0]["shift"] += 1
        return json.dumps(doc)

    def wrong_shape(text):
        doc = json.loads(text)
        doc["tensors"][1]["shape"][0] += 1
        return json.dumps(doc)

    def replace_init(model, name, array):
        for t in model.graph.initializer:
            if t.name == name:
                t.CopyFrom(numpy_helper.from_array(array, name))

    cases = {
        "shift.onnx": (lambda m: set_prop(m, "d2d_deploy.graph", shift_plus_one), "initializer 'conv1/shift_divisor' differs"),
        "shape.onnx": (lambda m: set_prop(m, "d2d_deploy.graph", wrong_shape), "inconsistent d2d_deploy metadata"),
        "json.onnx": (lambda m: set_prop(m, "d2d_deploy.graph", lambda t: t[:-5]), "not valid JSON"),
        "clip.onnx": (lambda m: replace_init(m, "conv1/clip_hi", np.array(100, np.int64)), "initializer 'conv1/clip_hi' differs"),
        "weight_dtype.onnx": (lambda m: replace_init(m, "conv1/weight", numpy_helper.to_array(
            next(t for t in m.graph.initializer if t.name == "conv1/weight")).astype(np.int16)), "conv1/weight' is int16"),
        "node.onnx": (lambda m: m.graph.node[3].CopyFrom(helper.make_node("Sub", list(m.graph.node[3].input), list(m.graph.node[3].output),
                                                                           name=m.graph.node[3].name)), "differs from the encoding of layer 'conv1'"),
        "props.onnx": (lambda m: set_prop(m, "input_scale", lambda v: "0.5"), "metadata_props['input_scale']"),
    }
    for name, (edit, fragment) in cases.items():
        path = edited(good, tmp_path, edit, name)
        code, _, err = run_cli(monkeypatch, capsys, *["verify", str(path)])
        assert_one_line_error(code, err, path, fragment)


def test_changed_weight_is_read_as_the_new_weight(written, tmp_path):
    """A parameter initializer is the source of the IntGraph's array (verify's mismatch test relies on it)."""
    graph, good = written[("conv3x3_s1", 0)]

    def flip(model):
        for t in model.graph.initializer:
            if t.name == "conv2/weight":
                w = numpy_helper.to_array(t).copy()
                w[0, 0, 0, 0] = -w[0, 0, 0, 0] if w[0, 0, 0, 0] else 5
                t.CopyFrom(numpy_helper.from_array(w, t.name))

    back = read_onnx(edited(good, tmp_path, flip, "flip.onnx"))
    diff = np.argwhere(back.layer("conv2").weight != graph.layer("conv2").weight)
    assert diff.tolist() == [[0, 0, 0, 0]]  # OIHW [0,0,0,0] is IR [co=0, i=0, j=0, ci=0]


def test_quantizer_test_networks_round_trip_and_match_onnxruntime(tmp_path):
    """Integration with the quantizer (H3): its graphs of the test-network zoo, rung 3 on each."""
    import testnets
    from d2d_deploy import quantize
    from d2d_deploy.verify import run_onnxruntime

    for name, (factory, shape) in testnets.TEST_NETWORKS.items():
        graph = quantize(factory(seed=0), "random", input_shape=shape, calib_frames=4, progress=False)
        path = tmp_path / f"{name}.q.onnx"
        write_onnx(graph, path)
        back = read_onnx(path)
        assert_graphs_equal(graph, back)
        images = np.concatenate(list(test_images(back.tensor(back.input).shape, n_random=1).values()))
        want = sim.simulate(back, images)
        got = run_onnxruntime(back, images, {"onnx_path": str(path)})
        for layer in back.layers:
            assert np.array_equal(got[layer.output], want[layer.output]), (name, layer.name)
