"""The supported-op table: one place that says what the quantizer accepts and why not.

Every check here carries the text of the error the user sees when it fails
("layer 'blocks.2.conv' (Conv2d): dilation 2 is not supported; supported: 1"), and
SUPPORTED_OPS.md is generated from this same table (`python -m d2d_deploy.quant.support_doc`),
so the documentation and the error messages cannot drift apart.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import torch
from torch import nn

from d2d_deploy.errors import UnsupportedError


def _pair(v: Any) -> tuple:
    return tuple(v) if isinstance(v, (tuple, list)) else (v, v)


def _show(v: Any) -> str:
    """A value as the user wrote it: 2 for (2, 2), 'reflect' for strings."""
    if isinstance(v, (tuple, list)) and len(set(v)) == 1:
        v = v[0]
    return repr(v) if isinstance(v, str) else str(v)


@dataclass(frozen=True)
class Check:
    """One attribute constraint of a module; its texts are the error message and the doc."""

    field: str  # the attribute as the user writes it
    supported: str  # what is supported, in words
    value: Callable[[nn.Module], Any]
    ok: Callable[[nn.Module], bool]


@dataclass(frozen=True)
class OpSpec:
    name: str  # "Conv2d"
    forms: str  # how it may be written in a model
    lowers_to: str  # what it becomes in the integer graph
    checks: tuple[Check, ...] = ()


def _conv_groups_ok(m: nn.Conv2d) -> bool:
    return m.groups == 1 or (m.groups == m.in_channels == m.out_channels)


OP_SPECS: dict[str, OpSpec] = {
    "Conv2d": OpSpec(
        "Conv2d", "nn.Conv2d (bias or not)",
        "`conv` (groups 1) or `dwconv` (depthwise); a following BatchNorm2d and ReLU/ReLU6 are fused into it",
        (
            Check("kernel_size", "1 to 7 (each side)", lambda m: _show(m.kernel_size),
                  lambda m: all(1 <= k <= 7 for k in _pair(m.kernel_size))),
            Check("stride", "1 or 2 (each side)", lambda m: _show(m.stride),
                  lambda m: all(s in (1, 2) for s in _pair(m.stride))),
            Check("dilation", "1", lambda m: _show(m.dilation), lambda m: all(d == 1 for d in _pair(m.dilation))),
            Check("padding_mode", "'zeros'", lambda m: _show(m.padding_mode), lambda m: m.padding_mode == "zeros"),
            Check("groups", "1, or groups = in_channels = out_channels (depthwise)",
                  lambda m: f"{m.groups} (in_channels {m.in_channels}, out_channels {m.out_channels})",
                  _conv_groups_ok),
        ),
    ),
    "BatchNorm2d": OpSpec(
        "BatchNorm2d", "nn.BatchNorm2d, directly after a Conv2d",
        "folded into the conv's int8 weights and lambda (float64, running statistics)",
        (
            Check("track_running_stats", "True (the folding uses the running mean and variance)",
                  lambda m: _show(m.track_running_stats), lambda m: m.track_running_stats and m.running_var is not None),
        ),
    ),
    "ReLU": OpSpec("ReLU", "nn.ReLU, F.relu, torch.relu, x.relu()",
                   "the clamp at 0 of the layer before it (uint8 output)"),
    "ReLU6": OpSpec("ReLU6", "nn.ReLU6, F.relu6",
                    "the clamp of the layer before it; its output range is capped at 6 (uint8 output)"),
    "MaxPool2d": OpSpec(
        "MaxPool2d", "nn.MaxPool2d", "`maxpool` (keeps its input's scale and dtype)",
        (
            Check("dilation", "1", lambda m: _show(m.dilation), lambda m: all(d == 1 for d in _pair(m.dilation))),
            Check("ceil_mode", "False", lambda m: _show(m.ceil_mode), lambda m: not m.ceil_mode),
            Check("return_indices", "False", lambda m: _show(m.return_indices), lambda m: not m.return_indices),
        ),
    ),
    "AvgPool2d": OpSpec(
        "AvgPool2d", "nn.AvgPool2d", "`avgpool` (window sum, then requantized)",
        (
            Check("ceil_mode", "False", lambda m: _show(m.ceil_mode), lambda m: not m.ceil_mode),
            Check("count_include_pad", "True (or no padding)", lambda m: _show(m.count_include_pad),
                  lambda m: m.count_include_pad or all(p == 0 for p in _pair(m.padding))),
            Check("divisor_override", "None", lambda m: _show(m.divisor_override), lambda m: m.divisor_override is None),
        ),
    ),
    "AdaptiveAvgPool2d": OpSpec(
        "AdaptiveAvgPool2d", "nn.AdaptiveAvgPool2d(1), F.adaptive_avg_pool2d(x, 1), x.mean((2, 3)) / torch.mean",
        "`avgpool` over the whole H x W (global average pool)",
        (
            Check("output_size", "1 (global average pool)", lambda m: _show(m.output_size),
                  lambda m: all(o == 1 for o in _pair(m.output_size))),
        ),
    ),
    "Flatten": OpSpec(
        "Flatten", "nn.Flatten(), torch.flatten(x, 1), x.flatten(1), x.view(x.size(0), -1), x.reshape(N, -1)",
        "nothing: the next Linear's weights are permuted to read the HWC tensor",
        (
            Check("start_dim", "1", lambda m: _show(m.start_dim), lambda m: m.start_dim == 1),
            Check("end_dim", "-1", lambda m: _show(m.end_dim), lambda m: m.end_dim in (-1, 3)),
        ),
    ),
    "Linear": OpSpec("Linear", "nn.Linear, on a flattened tensor", "`linear` (a following ReLU/ReLU6 is fused)"),
    "add": OpSpec("add", "a + b, torch.add(a, b), a.add(b) of two tensors of the same shape",
                  "`add` (residual; a following ReLU/ReLU6 is fused)"),
    "Dropout": OpSpec("Dropout", "nn.Dropout, nn.Dropout2d, nn.Identity", "nothing (identity at inference)"),
    "FCNN head": OpSpec("FCNN head", "a model with a `decode_spec` (the FCNN): its 3-channel output",
                        "`decode` appended after the head: sigmoid LUTs from the head's int8 scale, "
                        "integer barycenter, depth and LED (int32[4])"),
}

# Rules about where an op may appear; the text is the error message after "layer 'x' (Op): ".
RULES: dict[str, str] = {
    "trace": "torch.fx cannot trace the model's forward (data-dependent control flow or dynamic shapes are "
             "not supported; the forward must be one fixed sequence of tensor ops)",
    "bn_position": "BatchNorm2d must directly follow a Conv2d and be its only consumer (it is folded into the conv)",
    "act_position": "ReLU/ReLU6 must directly follow a Conv2d, BatchNorm2d, Linear, add or pooling layer and be "
                    "its only consumer (it is fused into that layer's clamp; after a MaxPool2d it moves before the "
                    "max, into the clamp of the layer feeding the pool, which the pool must be the only reader of)",
    "flat_consumer": "a flattened tensor may only feed a Linear",
    "linear_input": "Linear must consume a flattened tensor (use nn.Flatten or torch.flatten(x, 1) first)",
    "add_operands": "add needs two tensors of the same shape (no constants, no broadcasting, alpha 1)",
    "view": "view/reshape/flatten is only supported as a flatten to (N, C*H*W)",
    "mean": "mean is only supported over the spatial dims (2, 3) (global average pool)",
    "inputs": "the model must take exactly one image tensor as input",
    "input_shape": "the model must run on a 1 x C x H x W image of the --input-shape C,H,W it is quantized for",
    "finite": "every parameter and buffer (weights, biases, BatchNorm statistics) must be finite (no NaN or Inf)",
    "params": "parameters and buffers may only be used inside the supported modules",
    "outputs": "the model must return a tensor or a tuple/list of tensors",
}

FUNCTION_FORMS = ("F.relu, torch.relu, F.relu6, operator.add / torch.add, torch.flatten, F.adaptive_avg_pool2d, "
                  "torch.mean; methods .relu(), .add(), .flatten(), .view(), .reshape(), .mean(), .size(), "
                  ".contiguous()")


# Module classes -> table key (subclasses count; ReLU6 before its base Hardtanh is never matched).
_MODULE_KEYS = ((nn.Conv2d, "Conv2d"), (nn.BatchNorm2d, "BatchNorm2d"), (nn.ReLU6, "ReLU6"), (nn.ReLU, "ReLU"),
                (nn.MaxPool2d, "MaxPool2d"), (nn.AvgPool2d, "AvgPool2d"), (nn.AdaptiveAvgPool2d, "AdaptiveAvgPool2d"),
                (nn.Flatten, "Flatten"), (nn.Linear, "Linear"), (nn.modules.dropout._DropoutNd, "Dropout"), (nn.Identity, "Dropout"))


def check_finite(model: nn.Module, name: str) -> None:
    """Every floating parameter and buffer finite; else UnsupportedError naming the tensor."""
    for tensor_name, t in [*model.named_parameters(), *model.named_buffers()]:
        if t.is_floating_point():
            bad = ~torch.isfinite(t.detach())
            if bad.any():
                raise UnsupportedError(f"model '{name}': tensor '{tensor_name}' holds {int(bad.sum())} NaN/Inf "
                                       f"value(s) of {t.numel()}: {RULES['finite']}")


def unsupported(name: str, kind: str, why: str) -> UnsupportedError:
    return UnsupportedError(f"layer '{name}' ({kind}): {why}")


def check_module(name: str, module: nn.Module) -> OpSpec:
    """The spec of a supported module, after its checks; else UnsupportedError naming it and why."""
    kind = type(module).__name__
    key = next((k for cls, k in _MODULE_KEYS if isinstance(module, cls)), None)
    spec = OP_SPECS.get(key)
    if spec is None:
        known = ", ".join(k for k in OP_SPECS if k not in ("add", "FCNN head"))
        raise unsupported(name, kind, f"module {kind} is not supported; supported: {known} (see SUPPORTED_OPS.md)")
    for check in spec.checks:
        if not check.ok(module):
            raise unsupported(name, kind, f"{check.field} {check.value(module)} is not supported; "
                                          f"supported: {check.supported}")
    return spec
