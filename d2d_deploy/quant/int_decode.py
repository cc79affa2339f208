"""The integer decode (ir.py `decode`, run by sim.decode) applied to any FCNN head maps.

The integer FCNN's outputs (u_q8, v_q8, d_mm, led_u8) are sim.decode of its int8 head maps. To
separate the decode's effect from the quantization's, the float model's and onnxruntime's
logits are put on the integer graph's head grid and decoded by the same sim.decode:
    q = clamp(floor(logit / s + 1/2), out_lo, out_hi)      s = the head tensor's scale
which is what the head layer does to its real-valued result: ir.py's requantization floors
t >> shift after lambda_ added the rounding term 1 << (shift - 1), then clamps.

How the integer model's outputs must be read (HEAD_DECODE_RULE, also written into the
model's metadata): use the decode output, or decode the int8 head maps with the decode
layer's uint8 tables. Never with a float sigmoid of q * s: the head's range is capped at
|logit| 6.24 (capture.SIGMOID_SATURATION), where the 8-bit table reaches 0, so the float
sigmoid gives every background cell about sigmoid(-6.24) = 0.002 weight, about 0.75 over a
20x20 map, as much as the few target cells carry, and the barycenter is pulled towards the map centre.
"""
from __future__ import annotations

import numpy as np

from d2d_deploy.errors import QuantizationError
from d2d_deploy.ir import IntGraph, Layer
from d2d_deploy.quant.capture import SIGMOID_SATURATION

# what one unit of each decode output is: u_q8 / 256 = pixels, ..., led_u8 / 255 = probability
DECODE_UNITS = {"u_q8_per_px": 256, "v_q8_per_px": 256, "d_unit_m": 0.001, "led_scale": 255}

HEAD_DECODE_RULE = (
    "The output 'decode' is final: u = u_q8 / 256 px, v = v_q8 / 256 px, d = d_mm / 1000 m, "
    "LED = led_u8 / 255. To decode the int8 head maps yourself, look each code up in the decode "
    "layer's uint8 sigmoid tables (lut[k][q + 128], d2d_deploy/ir.py decode), counting every cell "
    "whose table entry is 0 as weight 0. Do not apply a float sigmoid to q * scale: the head range "
    f"is capped at |logit| {SIGMOID_SATURATION}, so every background cell would keep "
    f"sigmoid(-{SIGMOID_SATURATION}) = {1 / (1 + np.exp(SIGMOID_SATURATION)):.4f} weight and the "
    "barycenter is pulled to the map centre.")


def decode_layer(graph: IntGraph) -> Layer:
    """The graph's decode layer (QuantizationError if it has none: not an FCNN)."""
    layer = next((layer for layer in graph.layers if layer.op == "decode"), None)
    if layer is None:
        raise QuantizationError(f"graph '{graph.name}' has no decode layer: the decode is defined for the FCNN")
    return layer


def head_grid(graph: IntGraph) -> tuple[float, int, int]:
    """(scale, out_lo, out_hi) of the int8 maps the decode layer reads."""
    head = decode_layer(graph).inputs[0]
    producer = next(layer for layer in graph.layers if layer.output == head)
    return graph.tensor(head).scale, producer.out_lo, producer.out_hi


def quantize_head(logits: np.ndarray, graph: IntGraph) -> np.ndarray:
    """Float logits [N, 3, h, w] (NCHW, as torch gives them) -> int64 [N, h, w, 3] on the head grid."""
    scale, lo, hi = head_grid(graph)
    nhwc = np.asarray(logits, np.float64).transpose(0, 2, 3, 1)
    return np.clip(np.floor(nhwc / scale + 0.5), lo, hi).astype(np.int64)


def decode_units(decoded: np.ndarray) -> dict[str, np.ndarray]:
    """sim.decode output [N, 4] (u_q8, v_q8, d_mm, led_u8) -> {"u", "v" (px), "d" (m), "led"} float64."""
    out = np.asarray(decoded, np.float64)
    return {"u": out[:, 0] / DECODE_UNITS["u_q8_per_px"], "v": out[:, 1] / DECODE_UNITS["v_q8_per_px"],
            "d": out[:, 2] * DECODE_UNITS["d_unit_m"], "led": out[:, 3] / DECODE_UNITS["led_scale"]}


def decode_int8_maps(maps: np.ndarray, graph: IntGraph) -> dict[str, np.ndarray]:
    """int8 head maps [N, h, w, 3] -> (u, v, d, led) by the graph's own decode layer (sim.decode)."""
    from d2d_deploy.sim import decode

    layer = decode_layer(graph)
    return decode_units(decode(np.asarray(maps, np.int64), layer.lut, int(layer.attrs["d_max_mm"]),
                               int(layer.attrs["cell_px"])))


def integer_decode(logits: np.ndarray, graph: IntGraph) -> dict[str, np.ndarray]:
    """Float logits [N, 3, h, w] -> (u, v, d, led) as the integer graph would decode them."""
    return decode_int8_maps(quantize_head(logits, graph), graph)
