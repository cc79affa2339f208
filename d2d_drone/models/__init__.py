"""Model zoo: the FCNN (the paper's network, reconstructed) and the Frontnet-style baseline.

Checkpoints are dicts {"arch", "config", "state_dict"}; `load_checkpoint` rebuilds the
model from them alone.
"""
from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from d2d_deploy.errors import CheckpointError
from d2d_drone.models.fcnn import FCNN, FCNNConfig, decode_maps
from d2d_drone.models.frontnet import Frontnet, FrontnetConfig, project_pose

ARCHS = {"fcnn": (FCNN, FCNNConfig), "frontnet": (Frontnet, FrontnetConfig)}

__all__ = ["FCNN", "FCNNConfig", "Frontnet", "FrontnetConfig", "build_model", "decode_maps",
           "load_checkpoint", "save_checkpoint", "count_macs", "count_params", "project_pose"]


def build_model(arch: str, config: dict | None = None) -> nn.Module:
    if arch not in ARCHS:
        raise CheckpointError(f"unknown arch '{arch}'; known: {', '.join(ARCHS)}")
    model_cls, config_cls = ARCHS[arch]
    return model_cls(config_cls(**(config or {})))


def save_checkpoint(model: nn.Module, path: str | Path, extra: dict | None = None) -> None:
    torch.save({"arch": model.arch, "config": model.config.to_dict(), "state_dict": model.state_dict(),
                **(extra or {})}, path)


def load_checkpoint(path: str | Path, expect_arch: str | None = None) -> nn.Module:
    """Rebuild a model from a checkpoint file; errors name the file and what is wrong."""
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except FileNotFoundError:
        raise CheckpointError(f"checkpoint '{path}': no such file") from None
    except Exception as exc:  # torch raises many kinds for a corrupted file
        raise CheckpointError(f"checkpoint '{path}': cannot be read ({type(exc).__name__})") from None
    if not isinstance(ckpt, dict) or not {"arch", "config", "state_dict"} <= set(ckpt):
        raise CheckpointError(f"checkpoint '{path}': not a d2d_deploy checkpoint (needs arch, config, state_dict)")
    if expect_arch is not None and ckpt["arch"] != expect_arch:
        raise CheckpointError(f"checkpoint '{path}': arch is '{ckpt['arch']}', expected '{expect_arch}'")
    model = build_model(ckpt["arch"], ckpt["config"])
    try:
        model.load_state_dict(ckpt["state_dict"])
    except RuntimeError as exc:
        first = str(exc).splitlines()[1].strip() if len(str(exc).splitlines()) > 1 else str(exc)
        raise CheckpointError(f"checkpoint '{path}': state_dict does not match arch '{ckpt['arch']}': {first}") from None
    return model.eval()


def count_params(model: nn.Module) -> dict[str, int]:
    """Parameter counts: conv weights, all learnable parameters."""
    conv = sum(m.weight.numel() for m in model.modules() if isinstance(m, nn.Conv2d))
    return {"conv_weights": conv, "params": sum(p.numel() for p in model.parameters())}


def count_macs(model: nn.Module) -> list[dict]:
    """Per-layer MACs of Conv2d and Linear layers, from a forward pass with hooks."""
    rows: list[dict] = []
    hooks = []
    for name, mod in model.named_modules():
        if isinstance(mod, (nn.Conv2d, nn.Linear)):
            def hook(m, inp, out, name=name):
                if isinstance(m, nn.Conv2d):
                    kh, kw = m.kernel_size
                    macs = out.numel() * kh * kw * m.in_channels // m.groups
                    shape = tuple(out.shape[2:]) + (out.shape[1],)
                else:
                    macs = m.in_features * m.out_features
                    shape = (m.out_features,)
                rows.append({"name": name, "op": type(m).__name__, "out_hwc": shape, "macs": int(macs),
                             "weights": int(m.weight.numel())})
            hooks.append(mod.register_forward_hook(hook))
    try:
        with torch.no_grad():
            model.eval()(torch.zeros(1, *model.input_shape))
    finally:
        for h in hooks:
            h.remove()
    return rows
