"""The program image in L2, measured from a built ELF (what `report --build DIR` counts).

The image is every allocated section of the linked program that lands in L2: code, constants
(weights, kappa/lambda, LUTs, tile tables), data, bss, the stack the linker reserves and the
libraries linked in. Thread-local templates (.tbss, SHF_TLS without contents) are not counted:
their bytes are reserved by another section, and neither is the L3 image a project with
streamed params links in for the emulation (section codegen/l3.IMAGE_SECTION: it is L3). A backend's built program is described by a
ProgramElf: where its ELF is in the project, the readelf that reads it, and which address
ranges are L2 (None: the whole image, as for the rv32 build on QEMU's flat RAM). A backend
with its own ELF (e.g. a GVSoC build) registers one in PROGRAM_ELFS.
"""
from __future__ import annotations

import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

from d2d_deploy.codegen.l3 import IMAGE_SECTION
from d2d_deploy.errors import BuildError


@dataclass(frozen=True)
class ProgramElf:
    path: str  # relative to the project directory
    readelf: str
    l2_ranges: tuple[tuple[int, int], ...] | None  # [start, stop) byte addresses of L2; None = every section


PROGRAM_ELFS = {"rv32": ProgramElf("build-rv32/prog.elf", "riscv64-unknown-elf-readelf", None)}

# readelf -S -W: [Nr] Name Type Address Off Size ES Flg Lk Inf Al
_SECTION = re.compile(r"^\s*\[\s*\d+\]\s+(\S+)\s+(\S+)\s+([0-9a-f]+)\s+[0-9a-f]+\s+([0-9a-f]+)\s+[0-9a-f]+\s+(\S*)\s")


def l2_sections(elf: Path, readelf: str, l2_ranges) -> dict[str, int]:
    """Section name -> bytes of every allocated section of `elf` in L2."""
    if shutil.which(readelf) is None:
        raise BuildError(f"{readelf} not found (needed to measure {elf}); run `make setup` to install it")
    proc = subprocess.run([readelf, "-S", "-W", str(elf)], capture_output=True, text=True)
    if proc.returncode != 0:
        raise BuildError(f"{elf}: not a readable ELF ({proc.stderr.strip().splitlines()[0] if proc.stderr else 'readelf failed'})")
    sections = {}
    for line in proc.stdout.splitlines():
        m = _SECTION.match(line)
        if not m:
            continue
        name, kind, addr, size, flags = m.group(1), m.group(2), int(m.group(3), 16), int(m.group(4), 16), m.group(5)
        if "A" not in flags or size == 0 or ("T" in flags and kind == "NOBITS") or name == IMAGE_SECTION:
            continue
        if l2_ranges is None or any(lo <= addr < hi for lo, hi in l2_ranges):
            sections[name] = size
    if not sections:
        raise BuildError(f"{elf}: no allocated section in L2")
    return sections


def measure(project: str | Path, backend: str) -> dict:
    """{"backend", "elf", "sections": {name: bytes}, "total": bytes} of a built project."""
    if backend not in PROGRAM_ELFS:
        raise BuildError(f"--backend {backend}: no measured program image for it (one of {', '.join(PROGRAM_ELFS)})")
    spec = PROGRAM_ELFS[backend]
    elf = Path(project) / spec.path
    if not elf.is_file():
        raise BuildError(f"{elf}: not built; build it first (make -C {project} -f Makefile.{backend}, or "
                         f"`d2d-deploy verify --backend {backend} --build {project}`)")
    sections = l2_sections(elf, spec.readelf, spec.l2_ranges)
    return {"backend": backend, "elf": str(elf), "sections": sections, "total": sum(sections.values())}
