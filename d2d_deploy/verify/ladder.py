"""Verification: run a backend and the simulator on the same frames, compare every layer exactly.

A backend is a callable `backend(graph, images, options) -> {tensor name: int64 array}`:
images uint8 [N, H, W, C]; each result [N, ...] in the simulator's layout (HWC activations,
[N, 4] for decode), at least every layer's output tensor. `options` holds the command's
settings ("onnx_path": the model file, "build": a C project directory, ...); a backend may
add "backend_report" (text lines the command prints) and "backend_data" (JSON-able, written
to verify.json) to it. A backend is called once per chunk of frames. Backends live
in BACKENDS; another module adds its own with `register_backend(name, fn)` at import time
(modules listed in BACKEND_MODULES are imported on first use, so the CLI needs no edit).

`compare(graph, expected, actual)` -> VerifyReport (per layer: elements x frames, errors,
first mismatch); `verify_backend(graph_ref, images, outputs)` compares any outputs with a
fresh simulation of `graph_ref`; `run_verification` does frames in chunks with a progress bar.
"""
from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np

from d2d_deploy import plugins
from d2d_deploy.errors import DataError, UnsupportedError, VerificationError
from d2d_deploy.ir import IntGraph
from d2d_deploy.progress import progress_bar
from d2d_deploy.sim import simulate

Backend = Callable[[IntGraph, np.ndarray, dict], dict[str, np.ndarray]]
DECODE_FIELDS = ("u_q8", "v_q8", "d_mm", "led_u8")
BACKEND_MODULES = ("d2d_deploy.verify.c_backends", "d2d_deploy.verify.gvsoc")  # modules that register more backends (host, rv32, gvsoc)


def run_onnxruntime(graph: IntGraph, images: np.ndarray, options: dict) -> dict[str, np.ndarray]:
    """The onnx backend: onnxruntime (CPU) on options["onnx_path"] (else on the encoding of
    `graph`), every tensor of the graph exposed as an extra output, one frame per run."""
    import onnx

    from d2d_deploy.deps import require_onnxruntime
    from d2d_deploy.onnx_io import build_model, value_info

    ort = require_onnxruntime()

    model = onnx.load_model(options["onnx_path"]) if options.get("onnx_path") else build_model(graph)
    present = {o.name for o in model.graph.output}
    for name in graph.tensors:
        if name != graph.input and name not in present:
            model.graph.output.append(value_info(graph, name))
    settings = ort.SessionOptions()
    settings.intra_op_num_threads = settings.inter_op_num_threads = 1
    settings.log_severity_level = 3
    session = ort.InferenceSession(model.SerializeToString(), settings, providers=["CPUExecutionProvider"])
    names = [o.name for o in session.get_outputs()]
    per_frame = {name: [] for name in names}
    for frame in np.asarray(images, dtype=np.uint8):
        for name, value in zip(names, session.run(None, {graph.input: frame.transpose(2, 0, 1)[None]})):
            value = value.astype(np.int64)
            per_frame[name].append(value[0].transpose(1, 2, 0) if value.ndim == 4 else value[0])  # NCHW -> HWC
    return {name: np.stack(values) for name, values in per_frame.items()}


BACKENDS: dict[str, Backend] = {"onnx": run_onnxruntime}


def register_backend(name: str, backend: Backend) -> None:
    BACKENDS[name] = backend


def available_backends() -> dict[str, Backend]:
    """BACKENDS after importing the modules that register more (absent modules are skipped)."""
    for module in BACKEND_MODULES:
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name != module:
                raise
    return BACKENDS


def get_backend(name: str) -> Backend:
    backends = available_backends()
    if name not in backends:
        raise UnsupportedError(f"backend '{name}' is not available (available: {', '.join(sorted(backends))})")
    return backends[name]


@dataclass
class Mismatch:
    frame: int
    index: dict[str, int]  # {"h":, "w":, "c":} for activations, {"k":} for decode
    actual: int
    expected: int


@dataclass
class LayerResult:
    layer: str
    tensor: str
    elements: int  # elements of the tensor x frames
    errors: int
    first_mismatch: Mismatch | None = None


@dataclass
class VerifyReport:
    frames: int
    layers: list[LayerResult] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return all(r.errors == 0 for r in self.layers)

    @property
    def first_bad(self) -> LayerResult | None:
        return next((r for r in self.layers if r.errors), None)

    def merge(self, other: VerifyReport) -> VerifyReport:
        """This report followed by `other` (later frames of the same graph)."""
        if not self.layers:
            return other
        merged = []
        for a, b in zip(self.layers, other.layers):
            merged.append(LayerResult(a.layer, a.tensor, a.elements + b.elements, a.errors + b.errors, a.first_mismatch or b.first_mismatch))
        return VerifyReport(self.frames + other.frames, merged)

    def to_json(self) -> dict:
        return {"ok": self.ok, "frames": self.frames, "total_elements": sum(r.elements for r in self.layers),
                "total_errors": sum(r.errors for r in self.layers), "layers": [asdict(r) for r in self.layers]}

    def mismatch_line(self) -> str | None:
        bad = self.first_bad
        if bad is None:
            return None
        m = bad.first_mismatch
        where = ", ".join(f"{k}={v}" for k, v in m.index.items())
        if "k" in m.index:
            where += f" ({DECODE_FIELDS[m.index['k']]})"
        return (f"first mismatch: layer {bad.layer} (tensor {bad.tensor}), frame {m.frame}, index ({where}): "
                f"actual {m.actual}, expected {m.expected}")

    def render(self) -> list[str]:
        lines = [f"{r.layer}: Errors: {r.errors} out of {r.elements}" for r in self.layers]
        if not self.ok:
            lines.append(self.mismatch_line())
        return lines


def compare(graph: IntGraph, expected: dict[str, np.ndarray], actual: dict[str, np.ndarray], frame_offset: int = 0) -> VerifyReport:
    """Every layer's output: `actual` (a backend) against `expected` (the simulator), exactly."""
    frames = expected[graph.input].shape[0]
    report = VerifyReport(frames)
    for layer in graph.layers:
        want = expected[layer.output]
        if layer.output not in actual:
            raise VerificationError(f"the backend produced no tensor '{layer.output}' (layer {layer.name})")
        got = np.asarray(actual[layer.output])
        if got.shape != want.shape:
            raise VerificationError(f"layer {layer.name}: backend tensor '{layer.output}' has shape {got.shape}, expected {want.shape}")
        wrong = got.astype(np.int64) != want
        errors = int(np.count_nonzero(wrong))
        first = None
        if errors:
            position = tuple(int(i) for i in np.argwhere(wrong)[0])
            axes = ("h", "w", "c") if want.ndim == 4 else ("k",)
            first = Mismatch(position[0] + frame_offset, dict(zip(axes, position[1:])), int(got[position]), int(want[position]))
        report.layers.append(LayerResult(layer.name, layer.output, int(want.size), errors, first))
    return report


def verify_backend(graph_ref: IntGraph, images: np.ndarray, backend_outputs: dict[str, np.ndarray]) -> VerifyReport:
    """Compare a backend's outputs on `images` with the simulator run of `graph_ref`."""
    return compare(graph_ref, simulate(graph_ref, images), backend_outputs)


def run_verification(graph: IntGraph, images: np.ndarray, backend: Backend, options: dict,
                     chunk_frames: int = 16, progress: bool = True) -> VerifyReport:
    """Backend vs simulator on all frames, `chunk_frames` at a time (bounded memory)."""
    report = VerifyReport(0)
    n = images.shape[0]
    with progress_bar(total=n, unit="frame", desc="verify", enabled=progress and n >= 8, leave=False) as bar:
        for start in range(0, n, chunk_frames):
            chunk = images[start : start + chunk_frames]
            expected = simulate(graph, chunk)
            report = report.merge(compare(graph, expected, backend(graph, chunk, options), frame_offset=start))
            bar.update(chunk.shape[0])
    return report


def center_crop(frames: np.ndarray, height: int, width: int, source: str) -> np.ndarray:
    """Centre-crop [N, H, W, ...] frames to height x width (top/left offset (H - h) // 2)."""
    h, w = frames.shape[1:3]
    if h < height or w < width:
        raise DataError(f"{source}: frames are {h}x{w} pixels, cannot be cropped to the graph input {height}x{width}")
    top, left = (h - height) // 2, (w - width) // 2
    return frames[:, top : top + height, left : left + width]


def load_frames(graph: IntGraph, n: int, data: str | None = None, seed: int = 0) -> np.ndarray:
    """n uint8 frames [n, H, W, C] for the graph input: the dataset's first n images, centre-
    cropped, or uniform random ones from `seed`."""
    h, w, c = graph.tensor(graph.input).shape
    if data is None:
        return np.random.default_rng(seed).integers(0, 256, (n, h, w, c), dtype=np.uint8)
    images = plugins.hook("load_dataset", f"--data {data}")(data, max_frames=n).image
    if images.shape[0] < n:
        raise DataError(f"{data}: has {images.shape[0]} frames, {n} requested")
    if images.ndim == 3:
        images = images[..., None]  # grayscale [N, H, W] -> [N, H, W, 1]
    if images.shape[3] != c:
        raise DataError(f"{data}: images have {images.shape[3]} channel(s), the graph input has {c}")
    return np.ascontiguousarray(center_crop(images[:n], h, w, data))
