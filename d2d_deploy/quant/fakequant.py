"""QuantNet: the captured network as a torch module, run in float or in fake-quant.

Float mode is the BN-folded float network (used for calibration). Fake-quant mode does the
integer arithmetic of the contract in floating point: int8 weights round(W / s_w), the
accumulator, t = kappa * acc + lambda and floor(t / 2^shift) clamped to the output dtype,
with kappa and lambda computed here from the scales (`int_params`, by the formula of
quant/requant.py). In float64 every value is an integer below 2^53, so fake-quant is the integer
network exactly; in float32 (QAT) the roundings are straight-through estimators, so the
weights and biases can be fine-tuned through them.
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from d2d_deploy.ir import DTYPE_RANGE
from d2d_deploy.quant.capture import FloatGraph, FLayer
from d2d_deploy.quant.requant import fixed_point, rounding_term


def floor_ste(x: torch.Tensor) -> torch.Tensor:
    """floor(x) forward, identity gradient (straight-through)."""
    return x + (torch.floor(x) - x).detach()


def weight_scale(weight: torch.Tensor) -> torch.Tensor:
    """Per output channel symmetric scale max|W| / 127 (1 for an all-zero channel); no gradient."""
    peak = weight.detach().abs().flatten(1).amax(dim=1)
    return torch.where(peak > 0, peak / 127, torch.ones_like(peak))


class QLayer(nn.Module):
    """One integer layer: float parameters (BN folded) plus the quantization state."""

    def __init__(self, fl: FLayer, unsigned_out: bool):
        super().__init__()
        self.name, self.op, self.kind, self.act = fl.name, fl.op, fl.kind, fl.act
        self.inputs, self.output, self.attrs, self.cap, self.flat = list(fl.inputs), fl.output, dict(fl.attrs), fl.cap, fl.flat
        if fl.weight is not None:
            self.weight = nn.Parameter(fl.weight.float())
            bias = fl.bias if fl.bias is not None else torch.zeros(fl.weight.shape[0], dtype=torch.float64)
            self.bias = nn.Parameter(bias.float())
        else:
            self.weight = self.bias = None
        self.unsigned = unsigned_out
        self.lo, self.hi = DTYPE_RANGE["uint8" if unsigned_out else "int8"]
        self.s_in: list[float] = []  # scales of the inputs (set by calibration)
        self.s_out: float | None = None
        self.shift: int | None = None  # set by params.derive_params

    # -- integer parameters ---------------------------------------------------------------
    def int_params(self, shift: int, dtype=torch.float64) -> dict[str, torch.Tensor]:
        """w_q, kappa, kappa2, lambda_ as float tensors holding integers, for this shift.

        M = s_in * s_w / s_out (conv/linear), s_in / (K * s_out) (avgpool), s_i / s_out (add);
        kappa and lambda_ (offset b / s_out) by requant.fixed_point and rounding_term.
        """
        half = rounding_term(shift)
        out: dict[str, torch.Tensor] = {}
        if self.op in ("conv", "dwconv", "linear"):
            w = self.weight.to(dtype)
            s_w = weight_scale(w)
            view = (-1,) + (1,) * (w.dim() - 1)
            out["w_q"] = torch.clamp(floor_ste(w / s_w.view(view) + 0.5), -127, 127)
            alive = w.detach().abs().flatten(1).amax(dim=1) > 0  # an all-zero channel needs no multiplier
            out["kappa"] = fixed_point(self.s_in[0] * s_w / self.s_out, shift, torch.floor) * alive
            out["lambda_"] = fixed_point(self.bias.to(dtype) / self.s_out, shift, floor_ste) + half
        elif self.op == "avgpool":
            kh, kw = self.attrs["kernel"]
            m = torch.tensor(self.s_in[0] / (kh * kw * self.s_out), dtype=dtype)
            channels = self.out_channels
            out["kappa"] = fixed_point(m, shift, torch.floor).repeat(channels)
            out["lambda_"] = torch.full((channels,), float(half), dtype=dtype)
        elif self.op == "add":
            floor = lambda v: torch.floor(torch.tensor([v], dtype=dtype))  # noqa: E731 (python float -> tensor)
            out["kappa"] = fixed_point(self.s_in[0] / self.s_out, shift, floor)
            out["kappa2"] = fixed_point(self.s_in[1] / self.s_out, shift, floor)
            out["lambda_"] = torch.tensor([float(half)], dtype=dtype)
        return out

    out_channels: int = 0  # set by QuantNet from the tensor shapes

    # -- forward ---------------------------------------------------------------------------
    def _pad(self, x: torch.Tensor) -> torch.Tensor:
        t, l, b, r = self.attrs["pad"]
        return F.pad(x, (l, r, t, b)) if any((t, l, b, r)) else x

    def _accumulate(self, xs: list[torch.Tensor], w: torch.Tensor | None) -> torch.Tensor:
        """The linear part: conv / linear / window sum, with float or int8 weights."""
        x = xs[0]
        if self.op in ("conv", "dwconv"):
            groups = w.shape[0] if self.op == "dwconv" else 1
            return F.conv2d(self._pad(x), w, None, self.attrs["stride"], 0, 1, groups)
        if self.op == "linear":
            return x.flatten(1) @ w.t()
        if self.op == "avgpool":  # window sum, zero padding counted
            return F.avg_pool2d(self._pad(x), self.attrs["kernel"], self.attrs["stride"], divisor_override=1)
        raise AssertionError(self.op)

    def forward_float(self, xs: list[torch.Tensor]) -> torch.Tensor:
        if self.op == "maxpool":
            return F.max_pool2d(xs[0], self.attrs["kernel"], self.attrs["stride"], self.attrs["pad"][:2])
        if self.op == "add":
            y = xs[0] + xs[1]
        elif self.op == "avgpool":
            kh, kw = self.attrs["kernel"]
            y = self._accumulate(xs, None) / (kh * kw)
        else:
            y = self._accumulate(xs, self.weight.to(xs[0].dtype))
            y = y + self.bias.to(y.dtype).view((1, -1) + (1,) * (y.dim() - 2))
        if self.act == "relu":
            y = torch.relu(y)
        elif self.act == "relu6":
            y = torch.clamp(y, 0, 6)
        return self._shape_out(y)

    def forward_fake(self, xs: list[torch.Tensor]) -> torch.Tensor:
        """Integer-valued inputs -> integer-valued output (as floats), per the contract."""
        if self.op == "maxpool":
            return F.max_pool2d(xs[0], self.attrs["kernel"], self.attrs["stride"], self.attrs["pad"][:2])
        p = self.int_params(self.shift, xs[0].dtype)
        if self.op == "add":
            t = p["kappa"] * xs[0] + p["kappa2"] * xs[1] + p["lambda_"]
        else:
            acc = self._accumulate(xs, p.get("w_q"))
            view = (1, -1) + (1,) * (acc.dim() - 2)
            t = p["kappa"].view(view) * acc + p["lambda_"].view(view)
        y = torch.clamp(floor_ste(t / float(2 ** self.shift)), self.lo, self.hi)
        return self._shape_out(y)

    def _shape_out(self, y: torch.Tensor) -> torch.Tensor:
        return y.flatten(1) if self.flat else y


class QuantNet(nn.Module):
    """The captured network; `mode` is "float" or "fake". forward(x) takes what the float
    model takes (the frame as uint8 * input_scale, [N, C, H, W]) and returns the same outputs
    (in fake mode dequantized: q * scale), so it can be fine-tuned like the original."""

    def __init__(self, graph: FloatGraph, source: nn.Module | None = None):
        super().__init__()
        self.graph_name = graph.name
        self.input_shape = tuple(graph.input_shape)
        self.tensor_shapes = {n: t.shape for n, t in graph.tensors.items()}  # (C, H, W)
        self.unsigned = {n: t.unsigned for n, t in graph.tensors.items()}
        self.outputs = list(graph.outputs)
        self.decode = graph.decode
        self.qlayers = nn.ModuleList(QLayer(fl, graph.tensors[fl.output].unsigned) for fl in graph.layers)
        for q in self.qlayers:
            q.out_channels = graph.tensors[q.output].shape[0]
        self.scales: dict[str, float] = {}  # tensor name -> real value of one LSB
        self.mode = "float"
        for attr in ("arch", "config", "decode_spec", "crop", "crop_top"):  # quack like the source model
            if source is not None and hasattr(source, attr):
                setattr(self, attr, getattr(source, attr))

    def set_scales(self, scales: dict[str, float]) -> None:
        """Tensor scales; maxpool outputs inherit their input's scale."""
        self.scales = dict(scales)
        for q in self.qlayers:
            if q.op == "maxpool":
                self.scales[q.output] = self.scales[q.inputs[0]]
            q.s_in = [self.scales[n] for n in q.inputs]
            q.s_out = self.scales[q.output]

    def run(self, x: torch.Tensor, mode: str | None = None, quantized_input: bool = False) -> dict[str, torch.Tensor]:
        """Every tensor of the network for input x [N, C, H, W]; fake mode: integer-valued.

        quantized_input: x already holds the uint8 codes (fake mode), not uint8 * input_scale.
        """
        mode = mode or self.mode
        if mode == "fake" and not quantized_input:
            x = torch.clamp(floor_ste(x / self.scales["input"] + 0.5), 0, 255)
        values = {"input": x}
        for q in self.qlayers:
            xs = [values[n] for n in q.inputs]
            values[q.output] = q.forward_fake(xs) if mode == "fake" else q.forward_float(xs)
        return values

    def forward(self, x: torch.Tensor):
        values = self.run(x)
        outs = [values[n] * self.scales[n] if self.mode == "fake" else values[n] for n in self.outputs]
        return outs[0] if len(outs) == 1 else tuple(outs)

    def run_int(self, images: np.ndarray, batch: int = 64) -> dict[str, np.ndarray]:
        """Fake-quant in float64 on uint8 images [N, H, W, C] -> every tensor as int64 [N, H, W, C]
        (the simulator's layout; Linear outputs [N, 1, 1, K])."""
        images = images[..., None] if images.ndim == 3 else images
        chunks: dict[str, list[np.ndarray]] = {}
        with torch.no_grad():
            for i in range(0, len(images), batch):
                x = torch.from_numpy(np.ascontiguousarray(images[i:i + batch].transpose(0, 3, 1, 2))).double()
                for name, v in self.run(x, "fake", quantized_input=True).items():
                    v = v.view(v.shape[0], -1, 1, 1) if v.dim() == 2 else v
                    chunks.setdefault(name, []).append(v.permute(0, 2, 3, 1).numpy().astype(np.int64))
        return {name: np.concatenate(parts) for name, parts in chunks.items()}
