"""Dependencies that not every stage has: torch (the `torch` extra) and onnxruntime's floor.

torch: info, train, evaluate and quantize need it; report, codegen and verify do not. When
it is missing, those commands stop with `missing_torch(command)`, one line with the install
command, instead of a traceback.
onnxruntime: the floor in pyproject.toml is the first release whose CPU ConvInteger runs
uint8 activations x int8 weights (found by running `verify --backend onnx` on each release;
README, "Set-up"). `require_onnxruntime()` reads that floor from the installed package's
metadata (so it is stated once, in pyproject.toml) and refuses an older onnxruntime.
"""
from __future__ import annotations

import re
from importlib import metadata

from d2d_deploy.errors import DependencyError

DISTRIBUTION = "d2d-deploy"
TORCH_INSTALL = ("pip install 'd2d-deploy[torch]' (for the CPU-only wheel first: "
                 "pip install torch --index-url https://download.pytorch.org/whl/cpu)")


def missing_torch(command: str) -> DependencyError:
    return DependencyError(f"`d2d-deploy {command}` needs torch, which is not installed: {TORCH_INSTALL}")


def _release(version: str) -> tuple[int, ...]:
    """'1.24.1' -> (1, 24, 1); pre/post/local suffixes ('1.25.0.dev1', '2.13.0+cpu') are cut."""
    return tuple(int(part) for part in re.match(r"\d+(?:\.\d+)*", version).group(0).split("."))


def floor_of(package: str) -> str:
    """The `>=` floor that d2d-deploy's installed metadata gives `package`."""
    try:
        requirements = metadata.requires(DISTRIBUTION) or []
    except metadata.PackageNotFoundError:
        raise DependencyError(f"{DISTRIBUTION} is not installed as a package, so its dependency floors are unknown: "
                              "pip install -e . in the source tree") from None
    for requirement in requirements:
        match = re.fullmatch(rf"{re.escape(package)}\s*>=\s*([0-9][0-9.]*)", requirement.split(";")[0].strip())
        if match:
            return match.group(1)
    raise DependencyError(f"{DISTRIBUTION}'s metadata has no '{package}>=' requirement (reinstall: pip install -e .)")


def require_onnxruntime():
    """Import onnxruntime, refusing a release below the floor (its ConvInteger lacks uint8 x int8)."""
    import onnxruntime

    floor = floor_of("onnxruntime")
    if _release(onnxruntime.__version__) < _release(floor):
        raise DependencyError(f"onnxruntime {onnxruntime.__version__} is installed; the onnx backend needs >= {floor} "
                              f"(older ones have no CPU ConvInteger for uint8 x int8): pip install 'onnxruntime>={floor}'")
    return onnxruntime
