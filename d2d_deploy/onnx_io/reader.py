"""Integer ONNX -> IntGraph, refusing anything that is not exactly what writer.py produces.

The IntGraph is rebuilt from the metadata JSON (names, shapes, attrs, shift, clamps, meta)
and the parameter initializers (weights, kappa, lambda, LUTs). Then it is encoded again and
the file must match that encoding node for node, initializer for initializer: so what
onnxruntime executes from this file is exactly what the IntGraph (and hence codegen and the
simulator) means. Every failure is an OnnxFormatError, one line naming the file. Last, the
int32 proof is re-derived from the model's integers (d2d_deploy/proof.py): a model that breaks it is a
ModelError naming layer, channel and bound.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
from onnx import numpy_helper

from d2d_deploy.errors import ModelError, OnnxFormatError
from d2d_deploy.ir import IntGraph
from d2d_deploy.onnx_io.metadata import GRAPH_KEY, VERSION_KEY, MetadataError, graph_from_json
from d2d_deploy.onnx_io.initializers import layer_arrays
from d2d_deploy.proof import proof_problem
from d2d_deploy.onnx_io.validate import graph_problem
from d2d_deploy.onnx_io.writer import INTEGER_OPS, build_model

NOT_OURS = "expected an integer graph written by d2d-deploy quantize"


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return (text[0][:120] if text else type(exc).__name__)


def _load(path: Path) -> onnx.ModelProto:
    if not path.exists():
        raise OnnxFormatError(f"{path}: no such file")
    if not path.is_file():
        raise OnnxFormatError(f"{path}: is not a file")
    try:
        model = onnx.load_model(str(path), load_external_data=False)
    except Exception as exc:  # protobuf raises DecodeError/RuntimeError/... on corrupted bytes
        raise OnnxFormatError(f"{path}: corrupted or truncated ONNX file ({type(exc).__name__}: {_first_line(exc)})") from None
    if not model.graph.node:
        raise OnnxFormatError(f"{path}: empty or truncated ONNX file (no graph nodes); {NOT_OURS}")
    return model


def _check_integer_ops(path: Path, model: onnx.ModelProto) -> None:
    for i, node in enumerate(model.graph.node):
        if node.domain not in ("", "ai.onnx") or node.op_type not in INTEGER_OPS:
            label = node.name or f"#{i}"
            raise OnnxFormatError(f"{path}: node '{label}' ({node.op_type}) is not an integer op; {NOT_OURS}")


def _initializer_getter(model: onnx.ModelProto):
    initializers = {t.name: t for t in model.graph.initializer}

    def get(name: str, dtype, ndim: int) -> np.ndarray:
        if name not in initializers:
            raise MetadataError(f"initializer '{name}' is missing")
        array = numpy_helper.to_array(initializers[name])
        if array.dtype != dtype or array.ndim != ndim:
            raise MetadataError(f"initializer '{name}' is {array.dtype} {list(array.shape)}, expected {np.dtype(dtype)} with {ndim} dims")
        return array

    return get


def _node_key(node: onnx.NodeProto) -> tuple:
    """What a node computes (doc strings aside)."""
    return (node.op_type, node.domain, tuple(node.input), tuple(node.output), node.name,
            tuple(a.SerializeToString(deterministic=True) for a in node.attribute))


def _tensor_equal(a: onnx.TensorProto, b: onnx.TensorProto) -> bool:
    x, y = numpy_helper.to_array(a), numpy_helper.to_array(b)
    return x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x, y)


def _encoding_difference(model: onnx.ModelProto, expected: onnx.ModelProto) -> str | None:
    """The first way `model` differs from the writer's encoding of its own IntGraph, or None."""
    opsets = {(o.domain or "ai.onnx"): o.version for o in model.opset_import}
    want = {(o.domain or "ai.onnx"): o.version for o in expected.opset_import}
    if opsets != want:
        return f"opset {opsets}, the d2d_deploy encoding uses {want}"
    g, ge = model.graph, expected.graph
    for kind, got, exp in (("input", g.input, ge.input), ("output", g.output, ge.output)):
        if [v.SerializeToString(deterministic=True) for v in got] != [v.SerializeToString(deterministic=True) for v in exp]:
            return f"graph {kind}s {[v.name for v in got]} do not match the metadata's tensors {[v.name for v in exp]} (names, dtypes, shapes)"
    if len(g.node) != len(ge.node):
        return f"{len(g.node)} nodes, the metadata's layers encode to {len(ge.node)}"
    for node, node_exp in zip(g.node, ge.node):
        if _node_key(node) != _node_key(node_exp):
            layer = node_exp.name.rsplit("/", 1)[0]
            return f"node '{node.name}' ({node.op_type}) differs from the encoding of layer '{layer}' ('{node_exp.name}', {node_exp.op_type})"
    inits, inits_exp = {t.name: t for t in g.initializer}, {t.name: t for t in ge.initializer}
    if set(inits) != set(inits_exp):
        extra, missing = sorted(set(inits) - set(inits_exp)), sorted(set(inits_exp) - set(inits))
        return f"initializers differ from the encoding (extra {extra[:3]}, missing {missing[:3]})"
    for name, tensor in inits_exp.items():
        if not _tensor_equal(inits[name], tensor):
            return f"initializer '{name}' differs from the value the metadata implies (shift, clamp or constant)"
    props = {p.key: p.value for p in model.metadata_props if p.key != VERSION_KEY}
    props_exp = {p.key: p.value for p in expected.metadata_props if p.key != VERSION_KEY}
    for key in sorted(set(props) | set(props_exp)):
        if props.get(key) != props_exp.get(key):
            return f"metadata_props['{key}'] does not match the graph metadata"
    return None


def read_onnx(path) -> IntGraph:
    """Rebuild the IntGraph written by write_onnx (every array, name, attr and meta identical)."""
    path = Path(path)
    model = _load(path)
    _check_integer_ops(path, model)
    props = {p.key: p.value for p in model.metadata_props}
    if GRAPH_KEY not in props and model.producer_name == "d2d_deploy":
        raise OnnxFormatError(f"{path}: truncated or damaged: written by d2d_deploy but metadata_props '{GRAPH_KEY}' is missing")
    if GRAPH_KEY not in props:
        raise OnnxFormatError(f"{path}: no '{GRAPH_KEY}' in metadata_props; {NOT_OURS}")
    get = _initializer_getter(model)
    try:
        graph = graph_from_json(props[GRAPH_KEY], lambda name, op: layer_arrays(name, op, get))
        if problem := graph_problem(graph):
            raise MetadataError(problem)
    except MetadataError as exc:
        raise OnnxFormatError(f"{path}: inconsistent d2d_deploy metadata: {exc}") from None
    if difference := _encoding_difference(model, build_model(graph)):
        raise OnnxFormatError(f"{path}: inconsistent with its d2d_deploy metadata: {difference}")
    if problem := proof_problem(graph):
        raise ModelError(f"{path}: {problem}")
    return graph
