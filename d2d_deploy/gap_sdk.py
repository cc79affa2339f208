"""The GAP SDK the generated GAP8 project is checked against: where its headers are, how to
compile against them.

The project builds with the GAP SDK's PMSIS on PulpOS v1 (gap_sdk's utils/rules/pmsis_rules.mk
picks it for GAP8 when PMSIS_OS=pulpos, the default). Its headers come from $GAP_SDK_HOME (a
user's own SDK) or from the trimmed snapshot beside the repository
(../shared/third_party/gap_sdk/gap_sdk-<commit>-gvsoc-subset.tar.xz), whose PulpOS v1 tree and
PMSIS/archi/hal header directories are extracted once into
${XDG_CACHE_HOME:-~/.cache}/d2d-deploy/gap_sdk-<commit>-pulpos (d2d_deploy/pulpos_gvsoc.py
builds PulpOS itself from the same tree).

`sdk_cflags(root, config)` are the flags of the SDK's own application build for GAP8 (the
-I/-include of gap8/rtos/pulp/pulp-os/mk/gap/__flags.mk, PulpOS's own stdio.h/string.h first)
rewritten for Debian's riscv64-unknown-elf-gcc: -march=rv32imc_zicsr instead of the GAP
toolchain's rv32imcxgap8, -DRV_ISA_RV32 so the headers do not use the Xpulp builtins, picolibc
only for what PulpOS's include/io does not provide (<stdint.h>, <stdarg.h>), and -isystem for
the rest so the SDK's own header warnings (it builds with -Wno-unused-function) are not ours. Nothing is linked: there is no GAP toolchain here.
"""
from __future__ import annotations

import os
import shutil
import tarfile
import tempfile
from pathlib import Path

from d2d_deploy.errors import BuildError

SDK_COMMIT = "a23026507efe"  # GreenWaves-Technologies/gap_sdk, the snapshot in ../shared
TARBALL = f"gap_sdk-{SDK_COMMIT[:7]}-gvsoc-subset.tar.xz"
# GAP SDK board configs (configs/<name>.sh) -> PulpOS v1 chip config (TARGET_NAME) and board define
CONFIGS = {"ai_deck": ("gap_rev1", "CONFIG_AI_DECK"), "gapuino_v3": ("gap8_revc", "CONFIG_GAPUINO")}
# PulpOS v1 header directories, in the SDK's include order (io first: PulpOS's own libc headers)
INCLUDE_DIRS = ("gap8/rtos/pulp/pulp-os/include/io", "gap8/rtos/pulp/pulp-os/include", "rtos/pmsis/api/include",
                "gap8/rtos/pulp/archi_pulp/include", "gap8/rtos/pulp/hal_pulp/include")
PULPOS_DIR = "gap8/rtos/pulp/pulp-os"  # PulpOS v1 sources (kernel, drivers, libs, rules/<chip>/link.ld)
ARCH_FLAGS = ["-march=rv32imc_zicsr", "-mabi=ilp32", "-D__riscv__", "-DRV_ISA_RV32", "--specs=picolibc.specs"]
# the SDK's own warning and section flags for applications (pulp-os mk/gap/__flags.mk), minus its -Wno-unused-*
SDK_WARN_FLAGS = ["-Wundef", "-fdata-sections", "-ffunction-sections"]


def cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "d2d-deploy" / f"gap_sdk-{SDK_COMMIT[:7]}-pulpos"


def tarball_path(repo_root: Path) -> Path:
    return Path(repo_root).resolve().parent / "shared" / "third_party" / "gap_sdk" / TARBALL


def _has_headers(root: Path) -> bool:
    return all((root / d).is_dir() for d in INCLUDE_DIRS + (f"{PULPOS_DIR}/kernel",)) and \
        (root / INCLUDE_DIRS[1] / "pmsis.h").is_file()


def sdk_root(repo_root: Path) -> Path:
    """The GAP SDK tree holding the PulpOS v1 headers ($GAP_SDK_HOME, else the extracted snapshot)."""
    home = os.environ.get("GAP_SDK_HOME")
    if home:
        if not _has_headers(Path(home)):
            raise BuildError(f"GAP_SDK_HOME={home}: no PulpOS v1 headers ({INCLUDE_DIRS[1]}/pmsis.h)")
        return Path(home)
    root = cache_dir() / "gap_sdk"
    if _has_headers(root):
        return root
    tarball = tarball_path(repo_root)
    if not tarball.is_file():
        raise BuildError(f"GAP SDK headers not found: set GAP_SDK_HOME or put {TARBALL} in {tarball.parent}")
    _extract_headers(tarball, cache_dir())
    return root


def _extract_headers(tarball: Path, dest: Path) -> None:
    """Extract PulpOS v1 and the header directories, into a temporary sibling renamed into place."""
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}.tmp-", dir=dest.parent))
    prefixes = tuple(f"gap_sdk/{d}/" for d in INCLUDE_DIRS + (PULPOS_DIR,))
    try:
        with tarfile.open(tarball) as tar:
            members = [m for m in tar.getmembers() if (m.isfile() or m.isdir()) and m.name.startswith(prefixes)]
            tar.extractall(tmp, members=members, filter="data")
        if dest.exists():
            shutil.rmtree(dest)
        os.rename(tmp, dest)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def sdk_cflags(root: Path, config: str) -> list[str]:
    """Compiler flags of the SDK's GAP8 application build for board `config` (a CONFIGS key)."""
    chip, board = CONFIGS[config]
    flags = ARCH_FLAGS + SDK_WARN_FLAGS + [f"-D{board}"]
    flags += ["-I", str(Path(root) / INCLUDE_DIRS[0])]  # before the compiler's libc: PulpOS's own stdio.h ...
    for d in INCLUDE_DIRS[1:]:
        flags += ["-isystem", str(Path(root) / d)]
    return flags + ["-include", f"rt/chips/{chip}/config.h"]
