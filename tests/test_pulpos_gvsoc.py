"""The generated GAP SDK project itself, unmodified (main.c, the pmsis backend, XPULP=1, CRC=1),
built with PulpOS v1 (tests/pulpos_gvsoc.py) and run on GVSoC gap8_revc: every layer's output
has the CRC-32 of the numpy simulator's bytes for main.c's synthetic frame (the first layer that
differs is named), and the printed pose is the simulator's.

GVSoC comes from the gvsoc build (`make gvsoc`; `make test` exports D2D_GVSOC_RUN). Under
CI=true a missing launcher, SDK or cross compiler is an error, not a skip.
"""
from __future__ import annotations

import os
import re
import shutil
import zlib
from pathlib import Path

import numpy as np
import pytest

from rungs import rung_unavailable

import random_graphs as testing
from d2d_deploy import sim
from d2d_deploy.errors import BuildError
from test_codegen_support import make_project

import pulpos_gvsoc

REPO = Path(__file__).resolve().parent.parent



def test_rewrite_xpulp_encodings():
    """Spot checks against GVSoC's ISA table (isa_riscv_gen.py), field by field."""
    rw = pulpos_gvsoc.rewrite_xpulp
    assert rw("  p.elw t0,0x3C(s2)") == "  .insn i 0x03, 6, t0, 0x3C(s2)"
    assert rw("  p.bneimm x10,((3)*(1<<1))+1,lbl") == "  .insn b 0x63, 3, x10, x7, lbl"
    assert rw("  p.bclr x9, x12, 0, 5") == "  .insn r 0x33, 3, 96, x9, x12, x5"
    assert rw("  p.lw x12, x12(x11)") == "  .insn r 0x03, 7, 0x10, x12, x11, x12"
    assert rw("  sw x9,%tiny(__rt_dma_first_pending)(x0)") == "  sw x9,%lo(__rt_dma_first_pending)(x0)"
    with pytest.raises(BuildError, match="no .insn rewrite"):
        rw("  p.sw x1, 4(x2!)")


def test_fcnn_project_runs_through_pulpos_on_gvsoc(tmp_path):
    launcher = os.environ.get("D2D_GVSOC_RUN")
    if not launcher or not Path(launcher).is_file():
        rung_unavailable("no GVSoC launcher (D2D_GVSOC_RUN, set by `make test` after `make gvsoc`)")
    if shutil.which("riscv64-unknown-elf-gcc") is None:
        rung_unavailable("riscv64-unknown-elf-gcc not found; run `make setup`")
    graph = testing.fcnn_like_graph(seed=0)
    project = make_project(tmp_path / "fcnn", graph)
    try:
        elf = pulpos_gvsoc.build(project, tmp_path / "work", REPO)
    except BuildError as exc:
        if "GAP SDK headers not found" in str(exc):
            rung_unavailable(str(exc))
        raise
    out = pulpos_gvsoc.run(elf, Path(launcher), tmp_path / "work")
    cycles = dict(re.findall(r"^(\S+)\s+(\d+) cycles$", out, re.M))
    assert list(cycles) == [layer.name for layer in graph.layers], out
    assert all(int(c) > 0 for c in cycles.values())
    frame = ((np.arange(160 * 160) * 7) & 0xFF).astype(np.uint8).reshape(1, 160, 160, 1)  # main.c's frame
    want = sim.simulate(graph, frame)
    crcs = dict(re.findall(r"^(\S+)\s+crc32 ([0-9a-f]{8})$", out, re.M))
    assert list(crcs) == list(cycles), out
    for layer in graph.layers:  # in order: the first mismatch is the first bad layer
        info = graph.tensor(layer.output)
        data = np.asarray(want[layer.output][0]).astype({"uint8": "<u1", "int8": "<i1", "int32": "<i4"}[info.dtype])
        assert int(crcs[layer.name], 16) == zlib.crc32(data.tobytes()), f"first bad layer: {layer.name}\n{out}"
    u, v, d, led = (int(x) for x in want["decode"][0])
    assert f"u {u}/256 px, v {v}/256 px, d {d} mm, led {led}/255" in out, out
