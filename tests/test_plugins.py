"""The plugin interface: d2d_drone's commands and hooks are found by entry point, a missing hook is a typed error."""
from __future__ import annotations

import pytest

from d2d_deploy import plugins
from d2d_deploy.cli import cli


def test_the_task_registers_its_commands_and_every_hook():
    assert set(plugins.commands()) == {"info", "synth", "train", "evaluate"}
    from d2d_drone.data import load_dataset
    from d2d_drone.models import load_checkpoint

    assert plugins.hook("load_checkpoint", "test") is load_checkpoint
    assert plugins.hook("load_dataset", "test") is load_dataset
    assert {name: callable(plugins.hook(name, "test")) for name in plugins.HOOKS} == dict.fromkeys(plugins.HOOKS, True)


def test_the_cli_lists_task_commands_before_the_toolchain_ones():
    names = cli.list_commands(None)
    assert names[-4:] == ["quantize", "report", "codegen", "verify"] and set(names[:-4]) == {"info", "synth", "train", "evaluate"}


def test_a_missing_hook_is_a_plugin_error_naming_hook_and_flag(monkeypatch):
    monkeypatch.setattr(plugins, "entry_points", lambda group: [])
    with pytest.raises(plugins.PluginError, match=r"--calib x.h5 needs the task hook 'load_dataset'"):
        plugins.hook("load_dataset", "--calib x.h5")
    assert plugins.commands() == {}


def test_a_hook_provided_twice_is_an_error(monkeypatch):
    from importlib.metadata import EntryPoint

    twice = [EntryPoint("train_qat", "a.b:f", plugins.HOOKS_GROUP), EntryPoint("train_qat", "c.d:g", plugins.HOOKS_GROUP)]
    monkeypatch.setattr(plugins, "entry_points", lambda group: twice)
    with pytest.raises(plugins.PluginError, match="provided twice: a.b:f, c.d:g"):
        plugins.hook("train_qat", "--qat-epochs")
