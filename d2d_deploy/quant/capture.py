"""Graph capture: torch.fx trace of a model -> a FloatGraph of fusable float layers.

Each FloatGraph layer is one future integer layer: a Conv2d with its BatchNorm2d folded in
(float64) and its ReLU/ReLU6 fused, a Linear, a pool, or a residual add. Flatten and
Dropout disappear. Every node is checked against the support table (support.py); anything
else is an UnsupportedError naming the layer, the op and why.
"""
from __future__ import annotations

import inspect
import operator
from dataclasses import dataclass, field

import torch
import torch.fx
import torch.nn.functional as F
from torch import nn
from torch.fx.passes.shape_prop import ShapeProp

from d2d_deploy.errors import QuantizationError, UnsupportedError
from d2d_deploy.quant.fold import fold_batchnorm
from d2d_deploy.quant.support import FUNCTION_FORMS, RULES, _pair, check_module, unsupported

# |logit| beyond which round(255 * sigmoid) is 0 or 255: ln(2 * 255 - 1). The FCNN head's
# range is capped there, since the decode's 8-bit sigmoid cannot see past it.
SIGMOID_SATURATION = 6.24


@dataclass
class FTensor:
    name: str
    shape: tuple[int, int, int]  # (C, H, W); a Linear output is (K, 1, 1)
    unsigned: bool  # only values >= 0 (after ReLU, or pooled from such a tensor)


@dataclass
class FLayer:
    """One future integer layer, still in float: torch weight layout, BN folded (float64)."""

    name: str
    op: str  # conv | dwconv | linear | avgpool | maxpool | add
    inputs: list[str]
    output: str
    kind: str  # the torch modules it came from, e.g. "Conv2d+BatchNorm2d+ReLU"
    weight: torch.Tensor | None = None
    bias: torch.Tensor | None = None
    act: str = "none"  # none | relu | relu6
    attrs: dict = field(default_factory=dict)  # kernel, stride, pad (t, l, b, r); linear: flat_from (C, H, W)
    cap: float | None = None  # upper limit of the calibrated range (ReLU6: 6, decode head: sigmoid saturation)
    flat: bool = False  # output is [N, K] in torch (Linear, mean without keepdim, add of such)


@dataclass
class FloatGraph:
    name: str
    input_shape: tuple[int, int, int]  # (C, H, W)
    tensors: dict[str, FTensor]
    layers: list[FLayer]
    outputs: list[str]
    decode: dict | None = None  # the model's decode_spec when the integer decode is appended


@dataclass
class _Val:
    """What an fx node computes: an integer-graph tensor, maybe still open to fusion."""

    tensor: str
    layer: FLayer | None = None  # the producing layer while BN / activation may still fuse
    stage: str = "done"  # "conv" (BN or act may fuse), "requant" (act may fuse), "done"
    flat: tuple[int, int, int] | None = None  # (C, H, W) it was flattened from


_SHAPE = "shape"  # marker value of size()/.shape nodes, which only feed view/reshape

_RELU_FUNCS = {F.relu: "relu", torch.relu: "relu", F.relu6: "relu6"}
_ADD_FUNCS = (operator.add, torch.add)


def _fn_name(target) -> str:
    return getattr(target, "__name__", str(target))


class _Capture:
    def __init__(self, model: nn.Module, input_shape: tuple[int, int, int], name: str):
        self.model = model
        self.input_shape = tuple(input_shape)
        self.tensors: dict[str, FTensor] = {}
        self.layers: list[FLayer] = []
        self.vals: dict[torch.fx.Node, object] = {}
        self.name = name

    # -- helpers -------------------------------------------------------------------------
    def _unique(self, base: str) -> str:
        taken = {layer.name for layer in self.layers} | {"input"}
        name, k = base, 1
        while name in taken:
            name, k = f"{base}_{k}", k + 1
        return name

    def _shape(self, node: torch.fx.Node) -> tuple[int, ...]:
        meta = node.meta.get("tensor_meta")
        if meta is None or not hasattr(meta, "shape"):
            raise unsupported(node.name, "output", RULES["outputs"])
        return tuple(meta.shape)[1:]  # drop the batch

    def _tensor_val(self, node, arg, kind: str, flat_ok: bool = False) -> _Val:
        val = self.vals.get(arg) if isinstance(arg, torch.fx.Node) else None
        if not isinstance(val, _Val):
            raise unsupported(node.name, kind, RULES["add_operands"] if kind == "add" else RULES["params"])
        if val.flat is not None and not flat_ok:
            raise unsupported(node.name, kind, RULES["flat_consumer"])
        return val

    def _new_layer(self, node, layer: FLayer, stage: str, unsigned: bool, flat=None) -> None:
        shape = self._shape(node)
        shape3 = (shape[0], 1, 1) if len(shape) == 1 else tuple(shape)
        self.tensors[layer.output] = FTensor(layer.output, shape3, unsigned)
        layer.flat = flat is not None
        self.layers.append(layer)
        self.vals[node] = _Val(layer.output, layer, stage, flat)

    # -- ops -------------------------------------------------------------------------------
    def conv(self, node, name: str, m: nn.Conv2d) -> None:
        x = self._tensor_val(node, node.args[0], "Conv2d")
        kh, kw = _pair(m.kernel_size)
        if isinstance(m.padding, str):  # 'valid' or 'same' (stride 1): the extra pixel goes bottom/right
            pads = [0, 0] if m.padding == "valid" else [k - 1 for k in (kh, kw)]
            pad = (pads[0] // 2, pads[1] // 2, pads[0] - pads[0] // 2, pads[1] - pads[1] // 2)
        else:
            ph, pw = _pair(m.padding)
            pad = (ph, pw, ph, pw)
        op = "conv" if m.groups == 1 else "dwconv"
        layer = FLayer(self._unique(name), op, [x.tensor], "", "Conv2d",
                       weight=m.weight.detach().double().clone(),
                       bias=None if m.bias is None else m.bias.detach().double().clone(),
                       attrs={"kernel": (kh, kw), "stride": _pair(m.stride), "pad": pad})
        layer.output = layer.name
        self._new_layer(node, layer, "conv", False)

    def batchnorm(self, node, name: str, m: nn.BatchNorm2d) -> None:
        src = node.args[0]
        val = self.vals.get(src)
        if not (isinstance(val, _Val) and val.stage == "conv" and len(src.users) == 1):
            raise unsupported(name, "BatchNorm2d", RULES["bn_position"])
        layer = val.layer
        layer.weight, layer.bias = fold_batchnorm(layer.weight, layer.bias, m)
        layer.kind += "+BatchNorm2d"
        self.vals[node] = _Val(val.tensor, layer, "requant")

    def activation(self, node, name: str, act: str) -> None:
        src = node.args[0]
        kind = "ReLU6" if act == "relu6" else "ReLU"
        val = self.vals.get(src)
        if not isinstance(val, _Val):
            raise unsupported(name, kind, RULES["act_position"])
        if val.layer is not None and val.stage in ("conv", "requant") and len(src.users) == 1:
            layer = val.layer
            layer.act = act
            layer.kind += f"+{kind}"
            if act == "relu6":
                layer.cap = 6.0
            self.tensors[layer.output].unsigned = True
            self.vals[node] = _Val(val.tensor, None, "done", val.flat)
        elif act == "relu" and self.tensors[val.tensor].unsigned:
            self.vals[node] = val  # ReLU of a tensor that is already >= 0: the identity
        elif val.layer is not None and val.layer.op == "maxpool" and len(src.users) == 1:
            self._clamp_before_maxpool(src, val.layer, name, act, kind)
            self.vals[node] = _Val(val.tensor, None, "done", val.flat)
        else:
            raise unsupported(name, kind, RULES["act_position"])

    def _clamp_before_maxpool(self, pool_node, pool: FLayer, name: str, act: str, kind: str) -> None:
        """act(maxpool(y)) == maxpool(act(y)) (a clamp is monotone; padding never wins a max), so
        the clamp fuses into y's producer, if the maxpool is y's only reader."""
        tensor = pool.inputs[0]
        producer = next((layer for layer in self.layers if layer.output == tensor), None)
        n = pool_node.args[0]
        while isinstance(n, torch.fx.Node) and isinstance(self.vals.get(n), _Val) and self.vals[n].tensor == tensor:
            if len(n.users) != 1:
                producer = None  # y has another reader: clamping it would change that reader's input
                break
            n = n.args[0] if n.args else None
        if producer is None:
            raise unsupported(name, kind, RULES["act_position"])
        if act == "relu6":
            producer.act, producer.cap = "relu6", 6.0 if producer.cap is None else min(producer.cap, 6.0)
        elif producer.act == "none":
            producer.act = "relu"
        producer.kind += f"+{kind}"
        self.tensors[tensor].unsigned = True
        self.tensors[pool.output].unsigned = True

    def pool(self, node, name: str, op: str, kind: str, kernel, stride, padding) -> None:
        x = self._tensor_val(node, node.args[0], kind)
        ph, pw = _pair(padding)
        layer = FLayer(self._unique(name), op, [x.tensor], "", kind,
                       attrs={"kernel": _pair(kernel), "stride": _pair(stride if stride else kernel),
                              "pad": (ph, pw, ph, pw)})
        layer.output = layer.name
        self._new_layer(node, layer, "requant" if op == "avgpool" else "done", self.tensors[x.tensor].unsigned)

    def global_pool(self, node, name: str, kind: str, keepdim: bool) -> None:
        x = self._tensor_val(node, node.args[0], kind)
        c, h, w = self.tensors[x.tensor].shape
        layer = FLayer(self._unique(name), "avgpool", [x.tensor], "", kind,
                       attrs={"kernel": (h, w), "stride": (h, w), "pad": (0, 0, 0, 0)})
        layer.output = layer.name
        self._new_layer(node, layer, "requant", self.tensors[x.tensor].unsigned,
                        flat=None if keepdim else (c, 1, 1))

    def linear(self, node, name: str, m: nn.Linear) -> None:
        x = self.vals.get(node.args[0])
        if not isinstance(x, _Val) or x.flat is None:
            raise unsupported(name, "Linear", RULES["linear_input"])
        layer = FLayer(self._unique(name), "linear", [x.tensor], "", "Linear",
                       weight=m.weight.detach().double().clone(),
                       bias=None if m.bias is None else m.bias.detach().double().clone(),
                       attrs={"flat_from": x.flat})
        layer.output = layer.name
        self._new_layer(node, layer, "requant", False, flat=(m.out_features, 1, 1))

    def add(self, node) -> None:
        name = node.name
        args = list(node.args)
        if len(args) != 2 or any(k not in ("alpha",) for k in node.kwargs) or node.kwargs.get("alpha", 1) != 1:
            raise unsupported(name, "add", RULES["add_operands"])
        a, b = (self._tensor_val(node, arg, "add", flat_ok=True) for arg in args)
        if self._shape(args[0]) != self._shape(args[1]) or (a.flat is None) != (b.flat is None):
            raise unsupported(name, "add", RULES["add_operands"])
        layer = FLayer(self._unique(name), "add", [a.tensor, b.tensor], "", "add")
        layer.output = layer.name
        self._new_layer(node, layer, "requant", False, flat=a.flat)

    def flatten(self, node, kind: str) -> None:
        x = self._tensor_val(node, node.args[0], kind, flat_ok=True)
        in_shape, out_shape = self._shape(node.args[0]), self._shape(node)
        if len(out_shape) != 1 or out_shape[0] != int(torch.tensor(in_shape).prod()):
            raise unsupported(node.name, kind, RULES["view"])
        self.vals[node] = x if x.flat is not None else _Val(x.tensor, None, "done", self.tensors[x.tensor].shape)

    # -- the walk ----------------------------------------------------------------------------
    def call_module(self, node) -> None:
        name = str(node.target)
        m = self.model.get_submodule(name)
        check_module(name, m)
        if isinstance(m, nn.Conv2d):
            self.conv(node, name, m)
        elif isinstance(m, nn.BatchNorm2d):
            self.batchnorm(node, name, m)
        elif isinstance(m, nn.ReLU6):
            self.activation(node, name, "relu6")
        elif isinstance(m, nn.ReLU):
            self.activation(node, name, "relu")
        elif isinstance(m, nn.MaxPool2d):
            self.pool(node, name, "maxpool", "MaxPool2d", m.kernel_size, m.stride, m.padding)
        elif isinstance(m, nn.AvgPool2d):
            self.pool(node, name, "avgpool", "AvgPool2d", m.kernel_size, m.stride, m.padding)
        elif isinstance(m, nn.AdaptiveAvgPool2d):
            self.global_pool(node, name, "AdaptiveAvgPool2d", keepdim=True)
        elif isinstance(m, nn.Flatten):
            self.flatten(node, "Flatten")
        elif isinstance(m, nn.Linear):
            self.linear(node, name, m)
        else:  # Dropout / Identity
            self.vals[node] = self._tensor_val(node, node.args[0], type(m).__name__, flat_ok=True)

    def call_function(self, node) -> None:
        t = node.target
        if t in _RELU_FUNCS:
            self.activation(node, node.name, _RELU_FUNCS[t])
        elif t in _ADD_FUNCS:
            self.add(node)
        elif t is torch.flatten:
            self._flatten_dims(node, node.args[1:], node.kwargs)
        elif t is F.adaptive_avg_pool2d:
            size = node.args[1] if len(node.args) > 1 else node.kwargs.get("output_size")
            if any(o != 1 for o in _pair(size)):
                raise unsupported(node.name, "adaptive_avg_pool2d",
                                  f"output_size {size} is not supported; supported: 1 (global average pool)")
            self.global_pool(node, node.name, "adaptive_avg_pool2d", keepdim=True)
        elif t is torch.mean:
            self._mean(node)
        elif t is getattr and node.args[1] == "shape" or t is operator.getitem and self.vals.get(node.args[0]) == _SHAPE:
            self.vals[node] = _SHAPE
        else:
            raise unsupported(node.name, _fn_name(t), f"function {_fn_name(t)} is not supported; "
                                                       f"supported: {FUNCTION_FORMS} (see SUPPORTED_OPS.md)")

    def call_method(self, node) -> None:
        t = node.target
        if t in ("relu", "relu_"):
            self.activation(node, node.name, "relu")
        elif t == "add":
            self.add(node)
        elif t in ("view", "reshape"):
            self.flatten(node, t)
        elif t == "flatten":
            self._flatten_dims(node, node.args[1:], node.kwargs)
        elif t == "mean":
            self._mean(node)
        elif t == "size":
            self.vals[node] = _SHAPE
        elif t == "contiguous":
            self.vals[node] = self._tensor_val(node, node.args[0], t, flat_ok=True)
        else:
            raise unsupported(node.name, f".{t}()", f"method .{t}() is not supported; "
                                                     f"supported: {FUNCTION_FORMS} (see SUPPORTED_OPS.md)")

    def _flatten_dims(self, node, args, kwargs) -> None:
        start = args[0] if args else kwargs.get("start_dim", 0)
        end = args[1] if len(args) > 1 else kwargs.get("end_dim", -1)
        if start != 1 or end not in (-1, 3):
            raise unsupported(node.name, "flatten", f"start_dim {start}, end_dim {end} is not supported; "
                                                    "supported: start_dim 1, end_dim -1")
        self.flatten(node, "flatten")

    def _mean(self, node) -> None:
        dims = node.args[1] if len(node.args) > 1 else node.kwargs.get("dim")
        keepdim = node.args[2] if len(node.args) > 2 else node.kwargs.get("keepdim", False)
        dims = tuple(dims) if isinstance(dims, (tuple, list)) else (dims,)
        if sorted(d % 4 for d in dims if isinstance(d, int)) != [2, 3] or len(dims) != 2:
            raise unsupported(node.name, "mean", RULES["mean"])
        self.global_pool(node, node.name, "mean", keepdim=bool(keepdim))

    def run(self, gm: torch.fx.GraphModule) -> FloatGraph:
        placeholders = [n for n in gm.graph.nodes if n.op == "placeholder"]
        if len(placeholders) != 1:
            raise unsupported(self.name, "forward", RULES["inputs"])
        c, h, w = self.input_shape
        self.tensors["input"] = FTensor("input", (c, h, w), True)
        outputs: list[str] = []
        for node in gm.graph.nodes:
            if node.op == "placeholder":
                self.vals[node] = _Val("input")
            elif node.op == "get_attr":
                raise unsupported(node.name, "get_attr", RULES["params"])
            elif node.op == "call_module":
                self.call_module(node)
            elif node.op == "call_function":
                self.call_function(node)
            elif node.op == "call_method":
                self.call_method(node)
            elif node.op == "output":
                res = node.args[0]
                for arg in res if isinstance(res, (tuple, list)) else (res,):
                    val = self.vals.get(arg) if isinstance(arg, torch.fx.Node) else None
                    if not isinstance(val, _Val) or val.tensor == "input":
                        raise unsupported(self.name, "output", RULES["outputs"])
                    outputs.append(val.tensor)
        return FloatGraph(self.name, self.input_shape, self.tensors, self.layers, outputs)


def check_runs(model: nn.Module, input_shape: tuple[int, int, int], name: str) -> None:
    """Before tracing: the forward takes one image and runs on a [2, C, H, W] batch (else the
    error states the rule and torch's reason, not a torch.fx traceback)."""
    try:
        params = inspect.signature(model.forward).parameters.values()
    except (TypeError, ValueError):
        params = []
    needed = [p.name for p in params if p.default is inspect.Parameter.empty
              and p.kind in (inspect.Parameter.POSITIONAL_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)]
    if len(needed) != 1:
        raise UnsupportedError(f"model '{name}': forward takes {len(needed)} required input(s) "
                               f"({', '.join(needed) or 'none'}): {RULES['inputs']}")
    try:
        with torch.no_grad():
            model(torch.zeros(2, *input_shape))
    except Exception as exc:  # the model's own error: its first line says why
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        c, h, w = input_shape
        raise QuantizationError(f"model '{name}' cannot run on input {c},{h},{w} (C,H,W): {RULES['input_shape']}; "
                                f"torch says: {first}") from None


def capture(model: nn.Module, input_shape: tuple[int, int, int], name: str = "model") -> FloatGraph:
    """Trace `model` (eval mode) for inputs [N, C, H, W] and return its FloatGraph.

    A model with a `decode_spec` (the FCNN) gets its head marked for the integer decode.
    """
    model = model.eval()
    check_runs(model, input_shape, name)
    try:
        gm = torch.fx.symbolic_trace(model)
    except Exception as exc:  # TraceError, or any error raised while tracing
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:160]
        raise UnsupportedError(f"model '{name}': {RULES['trace']}: {first}") from None
    try:
        with torch.no_grad():
            ShapeProp(gm).propagate(torch.zeros(2, *input_shape))
    except Exception as exc:
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:160]
        c, h, w = input_shape
        raise QuantizationError(f"model '{name}' cannot run on input {c},{h},{w} (C,H,W): {first}") from None
    graph = _Capture(gm, input_shape, name).run(gm)
    spec = getattr(model, "decode_spec", None)
    if spec is not None:
        _mark_decode_head(graph, spec)
    return graph


def _mark_decode_head(graph: FloatGraph, spec: dict) -> None:
    head = graph.layers[-1] if graph.layers else None
    if (len(graph.outputs) != 1 or head is None or head.output != graph.outputs[0] or head.op != "conv"
            or head.act != "none" or graph.tensors[head.output].shape[0] != 3):
        raise unsupported(graph.outputs[0] if graph.outputs else graph.name, "FCNN head",
                          "a model with decode_spec must end in a 3-channel Conv2d without activation")
    head.cap = SIGMOID_SATURATION
    graph.decode = dict(spec)
