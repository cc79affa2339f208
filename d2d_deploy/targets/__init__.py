"""Target descriptions (hardware facts in JSON, e.g. gap8.json) and their command-line overrides.

`load_target("gap8" | path, overrides)` reads the JSON, applies overrides (tile budget `l1`,
L2 size `l2`, `cores`, `double_buffer`, `op_point`) and returns the resolved dict every later
stage uses (the plan stores it). Derived fields are computed here, once:
  l1.tile_budget_bytes = l1.total_bytes - sum(core_stack_bytes of the cores in use), unless `l1`
  is overridden. Byte sizes accept binary suffixes: 8k = 8K = 8KiB = 8KB = 8,192 B; M = MiB.
`target_options` is the click decorator shared by every command that plans (report, codegen).
"""
from __future__ import annotations

import copy
import json
import re
from importlib import resources
from pathlib import Path
from typing import Any

import click

from d2d_deploy.errors import D2DError

OVERRIDE_KEYS = ("l1", "l2", "cores", "double_buffer", "op_point")
_SUFFIX = {"": 1, "b": 1, "k": 1024, "kb": 1024, "kib": 1024, "m": 1024**2, "mb": 1024**2, "mib": 1024**2}
_REQUIRED = {"cores": int, "double_buffer": bool, "op_point": str, "op_points": dict, "l1": dict, "l2": dict, "dma": dict}


class TargetError(D2DError):
    """A target file is missing or malformed, or an override is out of range (exit 2).

    `option` names the command-line option at fault (None for file errors).
    """

    def __init__(self, message: str, option: str | None = None):
        super().__init__(message)
        self.option = option


def parse_bytes(value: int | str) -> int:
    """'36700', '36,700', '8k', '8KiB', '0.5MiB' -> bytes (binary suffixes); > 0 and whole."""
    if isinstance(value, bool):
        raise ValueError(f"'{value}' is not a byte size")
    if isinstance(value, int):
        number, mult = value, 1
    else:
        match = re.fullmatch(r"\s*([0-9][0-9_,]*(?:\.[0-9]+)?)\s*([a-zA-Z]*)\s*", str(value))
        if not match or match.group(2).lower() not in _SUFFIX:
            raise ValueError(f"'{value}' is not a byte size (examples: 36700, 8k, 8KiB, 1MiB)")
        number, mult = float(match.group(1).replace(",", "").replace("_", "")), _SUFFIX[match.group(2).lower()]
    total = number * mult
    if total <= 0 or total != int(total):
        raise ValueError(f"'{value}' is not a positive whole number of bytes")
    return int(total)


def _read_target_file(name_or_path: str) -> tuple[dict, str]:
    path = Path(name_or_path)
    if path.suffix == ".json" or path.is_file():
        source = str(path)
        try:
            text = path.read_text()
        except OSError as exc:
            raise TargetError(f"target file '{path}': cannot be read ({exc.strerror or type(exc).__name__})") from None
    else:
        resource = resources.files("d2d_deploy.targets") / f"{name_or_path}.json"
        if not resource.is_file():
            known = sorted(p.name[:-5] for p in resources.files("d2d_deploy.targets").iterdir() if p.name.endswith(".json"))
            raise TargetError(f"unknown target '{name_or_path}'; known: {', '.join(known)} (or a path to a .json file)",
                              "--target")
        source, text = f"{name_or_path} (built in)", resource.read_text()
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise TargetError(f"target file '{source}': not valid JSON (line {exc.lineno}: {exc.msg})") from None
    if not isinstance(data, dict):
        raise TargetError(f"target file '{source}': expected a JSON object")
    for key, kind in _REQUIRED.items():
        if not isinstance(data.get(key), kind):
            raise TargetError(f"target file '{source}': field '{key}' missing or not {kind.__name__}")
    for key in ("total_bytes", "core_stack_bytes"):
        if key not in data["l1"]:
            raise TargetError(f"target file '{source}': field 'l1.{key}' missing")
    for key in ("total_bytes", "code_reserve_bytes"):
        if key not in data["l2"]:
            raise TargetError(f"target file '{source}': field 'l2.{key}' missing")
    if "cost_fit" in data:
        _check_cost_fit(data["cost_fit"], source)
    return data, source


def _check_cost_fit(fit, source: str) -> None:
    """The optional GVSoC calibration (planner/cost.py calibration) must be complete and numeric."""
    from d2d_deploy.planner.cost import CONV_PATHS, OTHER_OPS

    def number(d, key):
        value = d.get(key) if isinstance(d, dict) else None
        return not isinstance(value, bool) and isinstance(value, (int, float)) and value >= 0

    def field(key):
        return fit.get(key) if isinstance(fit, dict) else None

    checks = [(f"conv_scale.{p}", number(field("conv_scale"), p)) for p in CONV_PATHS]
    checks += [(f"op_scale.{op}", number(field("op_scale"), op)) for op in OTHER_OPS]
    checks += [(f"conv_per_tile_cycles.{p}", number(field("conv_per_tile_cycles"), p)) for p in CONV_PATHS]
    checks += [(key, number(fit, key)) for key in ("conv_per_layer_cycles", "conv_border_cycles",
                                                   "op_per_tile_cycles", "op_per_layer_cycles", "dma_scale")]
    for name, ok in checks:
        if not ok:
            raise TargetError(f"target file '{source}': field 'cost_fit.{name}' missing or not a number >= 0")


def load_target(name_or_path: str = "gap8", overrides: dict[str, Any] | None = None) -> dict:
    """The resolved target: the JSON's facts with overrides applied and derived sizes filled in.

    overrides: {"l1": tile budget (bytes, int or '8k'), "l2": L2 size, "cores": int,
    "double_buffer": bool, "op_point": name}; None values are ignored.
    """
    raw, source = _read_target_file(name_or_path)
    target = copy.deepcopy(raw)
    given = {k: v for k, v in (overrides or {}).items() if v is not None}
    unknown = set(given) - set(OVERRIDE_KEYS)
    if unknown:
        raise TargetError(f"unknown target override(s): {', '.join(sorted(unknown))}; known: {', '.join(OVERRIDE_KEYS)}")
    l1, l2 = target["l1"], target["l2"]
    stacks = list(l1["core_stack_bytes"])
    cores = given.get("cores", target["cores"])
    if not isinstance(cores, int) or isinstance(cores, bool) or not 1 <= cores <= len(stacks):
        raise TargetError(f"cores {cores!r} out of range: {target['name']} has 1..{len(stacks)} cluster cores", "--cores")
    target["cores"] = cores
    target["cores_max"] = len(stacks)
    l1["stacks_bytes"] = sum(stacks[:cores])
    l1_capacity = l1["total_bytes"] - l1["stacks_bytes"]
    if "l1" in given:
        try:
            budget = parse_bytes(given["l1"])
        except ValueError as exc:
            raise TargetError(f"l1: {exc}", "--l1") from None
        if budget > l1_capacity:
            raise TargetError(f"l1 tile budget {budget:,} B exceeds {target['name']}'s L1: {l1['total_bytes']:,} B minus "
                              f"{l1['stacks_bytes']:,} B of core stacks = {l1_capacity:,} B", "--l1")
        l1["tile_budget_bytes"] = budget
    else:
        l1["tile_budget_bytes"] = l1_capacity
    if "l2" in given:
        try:
            l2["total_bytes"] = parse_bytes(given["l2"])
        except ValueError as exc:
            raise TargetError(f"l2: {exc}", "--l2") from None
    if l2["total_bytes"] <= l2["code_reserve_bytes"]:
        raise TargetError(f"l2 {l2['total_bytes']:,} B leaves nothing after the code reserve of "
                          f"{l2['code_reserve_bytes']:,} B", "--l2")
    l2.setdefault("align_bytes", 4)
    if "double_buffer" in given:
        target["double_buffer"] = bool(given["double_buffer"])
    op_point = given.get("op_point", target["op_point"])
    if op_point not in target["op_points"]:
        raise TargetError(f"op point '{op_point}' unknown; {target['name']} has: {', '.join(target['op_points'])}",
                          "--op-point")
    target["op_point"] = op_point
    target["source"] = source
    target["overrides"] = dict(sorted(given.items()))
    return target


class ByteSize(click.ParamType):
    """A click parameter for byte sizes with binary suffixes (8k, 8KiB, 36700)."""

    name = "BYTES"

    def convert(self, value, param, ctx):
        try:
            return parse_bytes(value)
        except ValueError as exc:
            self.fail(str(exc), param, ctx)


def target_options(func):
    """Add --target --l1 --l2 --cores --no-double-buffer --op-point to a click command.

    The command receives them as keyword arguments; pass those to `target_from_options`.
    """
    options = [
        click.option("--target", "target_name", default="gap8", show_default=True, metavar="NAME|FILE.json",
                     help="Target description (built-in name or JSON file)."),
        click.option("--l1", type=ByteSize(), default=None, help="L1 tile budget in bytes (8k, 8KiB, 36700)."),
        click.option("--l2", type=ByteSize(), default=None,
                     help="L2 size in bytes (512KiB); a network over it streams params / spills activations to L3."),
        click.option("--cores", type=int, default=None, help="Cluster cores to use."),
        click.option("--no-double-buffer", "no_double_buffer", is_flag=True, help="Single-buffer L1 tiles."),
        click.option("--op-point", "op_point", default=None, help="Operating point name (gap8: low, high)."),
    ]
    for option in reversed(options):
        func = option(func)
    return func


def target_from_options(kwargs: dict) -> dict:
    """Pop the target_options keywords from a command's kwargs and load the target.

    An out-of-range value becomes a click error on its option (exit 2).
    """
    name = kwargs.pop("target_name")
    overrides = {"l1": kwargs.pop("l1"), "l2": kwargs.pop("l2"), "cores": kwargs.pop("cores"),
                 "op_point": kwargs.pop("op_point"),
                 "double_buffer": False if kwargs.pop("no_double_buffer") else None}
    try:
        return load_target(name, overrides)
    except TargetError as exc:
        if exc.option:
            raise click.BadParameter(str(exc), param_hint=f"'{exc.option}'") from None
        raise
