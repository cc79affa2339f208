"""`quantize(...)`: model + calibration frames -> IntGraph (the Python API behind the CLI).

Steps: load the model (a task checkpoint, a module, or `package.module:factory` with an
optional state_dict), capture it with torch.fx (BN folded), calibrate activation ranges on
uint8 frames, derive the integer parameters with the int32 overflow proof, optionally fine-tune
the fake-quant network (QAT, the task's train_qat hook) and re-derive, then lower to the IntGraph.
Checkpoint files, dataset files, QAT and the accuracy table are the task's: they come through
the hooks of d2d_deploy.plugins. The
float network sees a frame as uint8 * input_scale (1/255 by default). Frames larger than the
model input are centre-cropped: the quantized Frontnet takes the 96x160 crop of the frame
(rows 32..127), exactly like Frontnet.crop.
"""
from __future__ import annotations

import importlib
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from d2d_deploy import plugins
from d2d_deploy.driver import Artifacts, front_end
from d2d_deploy.errors import CheckpointError, DataError, QuantizationError
from d2d_deploy.ir import IntGraph
from d2d_deploy.quant.calibrate import METHODS
from d2d_deploy.quant.fakequant import QuantNet
from d2d_deploy.quant.int_decode import DECODE_UNITS, HEAD_DECODE_RULE
from d2d_deploy.quant.int_params import LayerProof
from d2d_deploy.quant.support import check_finite

DEFAULT_CALIB_FRAMES = 256
DEFAULT_INPUT_SCALE = 1.0 / 255.0


@dataclass
class QuantResult:
    graph: IntGraph
    qnet: QuantNet  # the fake-quant network (mode "fake"), after QAT if any
    float_model: nn.Module
    stats: dict  # calibration per tensor
    proofs: dict[str, LayerProof]
    report: dict  # quant.json content
    ptq_proofs: dict[str, LayerProof] | None = None  # before QAT, when QAT ran
    artifacts: Artifacts | None = None  # every pass's output (d2d_deploy/driver.py)


# -- the model ------------------------------------------------------------------------------
def load_factory(spec: str):
    """'package.module:factory' -> the callable, imported from the cwd or PYTHONPATH."""
    mod_name, sep, attr = spec.partition(":")
    if not sep or not mod_name or not attr.isidentifier() or not all(p.isidentifier() for p in mod_name.split(".")):
        raise CheckpointError(f"--model '{spec}': expected package.module:factory")
    if "" not in sys.path and str(Path.cwd()) not in sys.path:
        sys.path.insert(0, "")
    try:
        module = importlib.import_module(mod_name)
    except Exception as exc:
        raise CheckpointError(f"--model '{spec}': cannot import module '{mod_name}' ({type(exc).__name__}: {exc})") from None
    factory = getattr(module, attr, None)
    if not callable(factory):
        raise CheckpointError(f"--model '{spec}': module '{mod_name}' has no callable '{attr}'")
    return factory


def load_model(checkpoint: str | Path | None = None, model_spec: str | None = None, arch: str | None = None,
               seed: int = 0) -> nn.Module:
    """A task checkpoint (the load_checkpoint hook), or a factory (`model_spec`) plus an optional state_dict file.

    The factory runs under torch.manual_seed(seed), so a randomly initialised network (`--model`
    without a state_dict, as `make budget` and `make host-test` use) is the same on every run.
    """
    if model_spec is None:
        if checkpoint is None:
            raise CheckpointError("no model: give a checkpoint or --model package.module:factory")
        return plugins.hook("load_checkpoint", "--checkpoint without --model")(checkpoint, expect_arch=arch)
    try:
        with torch.random.fork_rng():
            torch.manual_seed(seed)
            model = load_factory(model_spec)()
    except CheckpointError:
        raise
    except Exception as exc:
        raise CheckpointError(f"--model '{model_spec}': the factory failed ({type(exc).__name__}: {exc})") from None
    if not isinstance(model, nn.Module):
        raise CheckpointError(f"--model '{model_spec}': the factory returned {type(model).__name__}, not a torch nn.Module")
    if checkpoint is not None:
        try:
            state = torch.load(checkpoint, map_location="cpu", weights_only=False)
        except FileNotFoundError:
            raise CheckpointError(f"checkpoint '{checkpoint}': no such file") from None
        except Exception as exc:
            raise CheckpointError(f"checkpoint '{checkpoint}': cannot be read ({type(exc).__name__})") from None
        state = state.get("state_dict", state) if isinstance(state, dict) else state
        try:
            model.load_state_dict(state)
        except Exception as exc:
            first = str(exc).strip().splitlines()
            raise CheckpointError(f"checkpoint '{checkpoint}': state_dict does not fit --model '{model_spec}': "
                                  f"{first[1].strip() if len(first) > 1 else first[0]}") from None
    return model.eval()


# -- calibration frames ------------------------------------------------------------------------
def fit_frames(images: np.ndarray, input_shape: tuple[int, int, int], source: str) -> np.ndarray:
    """uint8 frames [N, H, W] or [N, H, W, C] -> [N, h, w, c] of the model input (centre crop)."""
    images = np.asarray(images)
    if images.ndim == 3:
        images = images[..., None]
    c, h, w = input_shape
    if images.ndim != 4 or images.dtype != np.uint8:
        raise DataError(f"{source}: frames must be uint8 [N, H, W] or [N, H, W, C], got {images.dtype} {images.shape}")
    n, fh, fw, fc = images.shape
    if fc != c or fh < h or fw < w:
        raise DataError(f"{source}: frames are {fh}x{fw}x{fc} (HxWxC) but the model input is {h}x{w}x{c}; "
                        "use frames at least as large with the same channels, or --calib random")
    top, left = (fh - h) // 2, (fw - w) // 2
    return np.ascontiguousarray(images[:, top:top + h, left:left + w])


def calibration_frames(calib, input_shape, frames: int | None, seed: int,
                       checkpoint: str | Path | None = None) -> tuple[np.ndarray, str]:
    """calib: 'random', a dataset path or a dataset, or a uint8 array -> (frames [N,H,W,C], description).

    From a dataset, the first frames the checkpoint was trained on (the training_frames hook:
    never a validation frame).
    """
    n = DEFAULT_CALIB_FRAMES if frames is None else frames
    if isinstance(calib, str) and calib == "random":
        if n <= 0:
            raise DataError("the calibration set is empty (--calib-frames 0)")
        c, h, w = input_shape
        rng = np.random.default_rng(seed)
        return rng.integers(0, 256, (n, h, w, c), dtype=np.uint8), f"random uint8 frames (seed {seed})"
    if isinstance(calib, (str, Path)) or hasattr(calib, "image"):
        name = str(calib) if isinstance(calib, (str, Path)) else "calibration dataset"
        train, rule = plugins.hook("training_frames", f"--calib {name}")(calib, checkpoint)
        if len(train) == 0:
            raise DataError(f"dataset '{name}': no training frames to calibrate on ({rule})")
        images = train.image[:n]
        source = f"{name}: the first {len(images)} of its {len(train)} training frames ({rule})"
    else:
        images, source = np.asarray(calib), "calibration frames"
        images = images if frames is None else images[:frames]
    if len(images) == 0:
        raise DataError(f"{source}: the calibration set is empty (0 frames)")
    return fit_frames(images, input_shape, source), source


# -- the pipeline ----------------------------------------------------------------------------
def _input_shape(model: nn.Module, input_shape) -> tuple[int, int, int]:
    shape = input_shape if input_shape is not None else getattr(model, "input_shape", None)
    if shape is None:
        raise QuantizationError("the model has no input_shape attribute: give --input-shape C,H,W")
    shape = tuple(int(s) for s in shape)
    if len(shape) != 3 or min(shape) <= 0:
        raise QuantizationError(f"input shape {shape}: expected three positive integers C,H,W")
    return shape


def _meta(model: nn.Module, qnet: QuantNet, input_scale: float, method: str, n_frames: int, source: str,
          qat_epochs: int, model_spec: str | None) -> dict:
    meta = {"input_scale": float(input_scale), "calibration": {"method": method, "frames": int(n_frames),
                                                              "source": source}, "qat_epochs": int(qat_epochs)}
    if hasattr(model, "arch"):
        meta["arch"] = str(model.arch)
        meta["config"] = dict(model.config.to_dict()) if hasattr(model, "config") else {}
    if model_spec is not None:
        meta["model"] = model_spec
    if hasattr(model, "crop_top"):  # Frontnet: the network takes the central rows of the frame
        frame = int(model.config.frame_size)
        meta["input_crop"] = {"frame_hw": [frame, frame], "top": int(model.crop_top),
                              "left": (frame - qnet.input_shape[2]) // 2}
    if qnet.decode is not None:
        meta["decode"] = {**DECODE_UNITS, "d_max_m": float(qnet.decode["d_max"]), "cell_px": int(qnet.decode["cell_px"]),
                          "outputs": ["u_q8", "v_q8", "d_mm", "led_u8"], "how_to_decode": HEAD_DECODE_RULE}
    return meta


def quantize_model(model: nn.Module | str | Path, calib="random", *, input_shape=None, method: str = "minmax",
                   calib_frames: int | None = None, input_scale: float = DEFAULT_INPUT_SCALE, qat_epochs: int = 0,
                   qat_data=None, qat_lr: float = 1e-4, qat_frames: int | None = None, seed: int = 0,
                   model_spec: str | None = None, arch: str | None = None, name: str | None = None,
                   eval_data=None, eval_frames: int | None = None, progress: bool = True) -> QuantResult:
    """The whole quantizer; `quantize` returns only the graph. See the module docstring."""
    from d2d_deploy.quant.report import build_report

    if method not in METHODS:
        raise QuantizationError(f"--method '{method}': one of {', '.join(METHODS)}")
    if not input_scale > 0:
        raise QuantizationError(f"--input-scale {input_scale}: must be > 0")
    checkpoint = model if isinstance(model, (str, Path)) else None  # its training record picks the frames
    if isinstance(model, (str, Path)) or model is None:
        model = load_model(model, model_spec, arch, seed)
    model = model.eval()
    shape = _input_shape(model, input_shape)
    name = name or getattr(model, "arch", None) or type(model).__name__
    check_finite(model, name)
    if eval_data is not None and getattr(model, "decode_spec", None) is None:
        raise QuantizationError(f"--eval-data: the float vs int8 accuracy table is defined for the FCNN (a model with "
                                f"a decode_spec); model '{name}' has none")
    calib_set: dict = {}  # read after capture, so an unsupported model is reported before a bad file

    def frames() -> np.ndarray:
        calib_set["frames"], calib_set["source"] = calibration_frames(calib, shape, calib_frames, seed, checkpoint)
        return calib_set["frames"]

    def meta(qnet: QuantNet) -> dict:
        return _meta(model, qnet, input_scale, method, len(calib_set["frames"]), calib_set["source"], qat_epochs, model_spec)

    qat = (lambda qnet: _qat(qnet, qat_data, qat_epochs, qat_lr, qat_frames, seed, checkpoint, progress)) \
        if qat_epochs > 0 else None
    art = front_end(model, shape, name, frames, input_scale, method, qat=qat, meta=meta, progress=progress)
    graph, qnet, stats, proofs, ptq_graph, history = art.graph, art.qnet, art.stats, art.proofs, art.ptq_graph, art.qat_history
    accuracy = None
    if eval_data is not None:
        accuracy_table = plugins.hook("accuracy_table", "--eval-data")
        graphs = {"int8 PTQ": ptq_graph, "int8 QAT": graph} if qat_epochs > 0 else {"int8 PTQ": graph}
        accuracy = accuracy_table(model, graphs, eval_data, max_frames=eval_frames, progress=progress)
    report = build_report(graph, qnet, stats, proofs, history=history, accuracy=accuracy)
    return QuantResult(graph, qnet, model, stats, proofs, report, art.ptq_proofs, art)


def _qat(qnet: QuantNet, data, epochs: int, lr: float, frames: int | None, seed: int, checkpoint, progress: bool):
    return plugins.hook("train_qat", "--qat-epochs")(qnet, data, epochs, lr, frames, seed, progress,
                                                      checkpoint=checkpoint)


def quantize(model_or_checkpoint_path, calib="random", **kwargs) -> IntGraph:
    """Quantize a model (nn.Module or d2d_deploy checkpoint path) -> IntGraph (.to_onnx(path)).

    calib: 'random' (uniform uint8 frames), an .h5 dataset path or a dataset (the first frames the
    checkpoint was trained on: the training_frames hook), or uint8 frames (used as given).
    kwargs: input_shape (C,H,W), method ('minmax'|'percentile'|'mse'), calib_frames,
    input_scale, qat_epochs + qat_data, seed, model_spec ('pkg.mod:factory'), arch,
    report (path of quant.json), progress.
    """
    report_path = kwargs.pop("report", None)
    result = quantize_model(model_or_checkpoint_path, calib, **kwargs)
    if report_path is not None:
        from d2d_deploy.atomic import write_json_atomic
        from d2d_deploy.quant.report import json_default

        write_json_atomic(report_path, result.report, default=json_default)
    return result.graph
