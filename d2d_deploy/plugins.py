"""The toolchain's plugin interface: what a task package adds to it, found by entry point.

The toolchain never imports a task package (tests/test_import_graph.py checks it). A task
declares, in its distribution's metadata (pyproject `[project.entry-points."<group>"]`):

- group `d2d_deploy.commands`: `name = "module:click_command"`, extra CLI commands. The CLI
  lists them by name and imports a command's module only when it runs, so `d2d-deploy report`
  stays torch-free.
- group `d2d_deploy.task_hooks`: `name = "module:callable"`, the task's part of `quantize`
  and `verify`, one callable per name in HOOKS (its signature is the value there). A hook is
  looked up only when the run needs it; a missing one is a PluginError naming the hook and
  the flag that needs it.

d2d_drone (the nano-drone task in this repository) registers synth/train/evaluate/info and
all five hooks.
"""
from __future__ import annotations

from importlib.metadata import EntryPoint, entry_points

from d2d_deploy.errors import D2DError

COMMANDS_GROUP = "d2d_deploy.commands"
HOOKS_GROUP = "d2d_deploy.task_hooks"
HOOKS = {
    "load_checkpoint": "(path, expect_arch: str | None) -> torch nn.Module in eval mode, with input_shape",
    "load_dataset": "(path, split: int | None = None, max_frames: int | None = None) -> dataset: .image uint8 "
                    "[N, H, W] or [N, H, W, C], len(), .subset(indices)",
    "training_frames": "(data: path or dataset, checkpoint: path | None) -> (dataset of the frames the checkpoint "
                       "was trained on, in file order; str saying how they were chosen)",
    "train_qat": "(qnet, data, epochs: int, lr: float, frames: int | None, seed: int, progress: bool, "
                 "checkpoint: path | None = None) -> history",
    "accuracy_table": "(float_model, graphs: {label: IntGraph}, data, max_frames: int | None, progress: bool) -> dict",
}


class PluginError(D2DError):
    """A task hook or command that no installed package provides (or that two provide)."""


def _group(group: str) -> list[EntryPoint]:
    return list(entry_points(group=group))


def commands() -> dict[str, EntryPoint]:
    """Task commands by name, in the order their package declares them (not imported)."""
    found: dict[str, EntryPoint] = {}
    for ep in _group(COMMANDS_GROUP):
        if ep.name in found and found[ep.name].value != ep.value:
            raise PluginError(f"command '{ep.name}' is registered twice ({found[ep.name].value}, {ep.value})")
        found[ep.name] = ep
    return found


def hook(name: str, needed_for: str):
    """The callable registered for hook `name` (one of HOOKS); `needed_for` names the flag in errors."""
    if name not in HOOKS:
        raise KeyError(name)
    eps = {ep.value: ep for ep in _group(HOOKS_GROUP) if ep.name == name}
    if not eps:
        raise PluginError(f"{needed_for} needs the task hook '{name}', which no installed package provides "
                          f"(entry-point group {HOOKS_GROUP}; d2d_drone provides it: pip install -e .)")
    if len(eps) > 1:
        raise PluginError(f"task hook '{name}' is provided twice: {', '.join(sorted(eps))}")
    return next(iter(eps.values())).load()
