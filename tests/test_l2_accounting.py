"""The L2 figure of the report against a real build: the plan's estimate must cover every L2
section of the linked rv32 ELF plus the heap-allocated activation arena, the measured report
(`report --build`) must equal exactly that, and the tile-table bytes the plan counts must be
the sizes the linker gave the tables' symbols. The FCNN at 2 KiB of L1 has ~2,600 tiles, so a
plan that forgets the tables (or that keeps 76 B per tile) fails here.
"""
from __future__ import annotations

import json
import shutil
import subprocess

import pytest

from rungs import rung_unavailable

from d2d_deploy.codegen import build as cbuild
from d2d_deploy.codegen import program_image
from d2d_deploy.planner.plan import plan_network
from d2d_deploy.planner.report import build_report
from d2d_deploy.targets import load_target
import random_graphs as testing
from test_codegen_support import build_shared, make_project

TOOLS = ("riscv64-unknown-elf-gcc", "riscv64-unknown-elf-readelf", "riscv64-unknown-elf-nm", "make")


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    missing = [t for t in TOOLS if shutil.which(t) is None]
    if missing:
        rung_unavailable(f"needs {missing}")
    graph = testing.fcnn_like_graph(seed=1)
    overrides = {"l1": "2500"}  # many tiles; the FCNN's decode needs 2,436 B (its per-core sums)
    project = make_project(tmp_path_factory.mktemp("l2acct") / "p", graph, overrides)
    build_shared(project, "rv32")
    return graph, plan_network(graph, load_target("gap8", overrides)), project


def test_estimate_covers_the_elf_and_the_arena(built):
    graph, plan, project = built
    image = program_image.measure(project, "rv32")
    assert {".text", ".bss", ".stack"} <= set(image["sections"])
    estimate = build_report(graph, plan)["l2"]
    assert not estimate["measured"] and "ESTIMATE" in estimate["code_and_runtime_source"]
    assert estimate["used"] == plan.l2_used == sum(estimate["breakdown"].values())
    assert estimate["used"] >= image["total"] + plan.l2_arena_bytes
    measured = build_report(graph, plan, image=image)["l2"]
    assert measured["used"] == image["total"] + plan.l2_arena_bytes == sum(measured["breakdown"].values())
    assert measured["measured"] and measured["breakdown"]["code_and_runtime"] > 0


def test_tile_tables_are_what_the_linker_placed(built):
    _, plan, project = built
    elf = project / cbuild.BUILD_DIRS["rv32"] / "prog.elf"
    out = subprocess.run(["riscv64-unknown-elf-nm", "-S", str(elf)], capture_output=True, text=True, check=True).stdout
    symbols = [line.split() for line in out.splitlines()]
    tables = sum(int(s[1], 16) for s in symbols if len(s) == 4 and (s[3] in ("tiles", "shapes")
                                                                    or s[3].startswith("d2d_layer_l")))
    assert tables == plan.l2_tables_bytes
    assert sum(len(lp.tiles) for lp in plan.layers) > 1500 and tables < 16 * sum(len(lp.tiles) for lp in plan.layers)


def test_report_cli_measures_a_build_and_refuses_another_plan(built, tmp_path):
    graph, plan, project = built
    from click.testing import CliRunner

    from d2d_deploy.cli import cli

    graph.to_onnx(tmp_path / "m.q.onnx")
    out = tmp_path / "r.json"
    result = CliRunner().invoke(cli, ["report", str(tmp_path / "m.q.onnx"), "--l1", "2500", "--build", str(project),
                                      "--json", str(out)])
    assert result.exit_code == 0, result.output
    data = json.loads(out.read_text())
    assert data["l2"]["measured"] and "measured: rv32 ELF" in result.output
    other = CliRunner().invoke(cli, ["report", str(tmp_path / "m.q.onnx"), "--build", str(project)])
    assert other.exit_code != 0 and "generated with another plan" in str(other.exception)


@pytest.mark.parametrize("kind", testing.KINDS)
def test_plan_counts_the_shapes_codegen_emits(kind):
    """The planner's table bytes (count_shapes on the plan's Tiles) equal what codegen's compact
    table holds (shapes found from the expanded, checked TileRows), at a budget giving many tiles."""
    from d2d_deploy.codegen import tile_table
    from d2d_deploy.codegen.layer_sources import layer_sources

    graph = testing.random_graph(kind, seed=2)
    for overrides in ({}, {"l1": "3k", "double_buffer": False}):
        plan = plan_network(graph, load_target("gap8", overrides))
        emitted = 0
        for src in layer_sources(graph, plan):
            shapes, entries = tile_table.compact(src.layer.name, src.tiles, src.plan.l1.buffers)
            assert len(entries) == len(src.tiles) and len(shapes) == tile_table.count_shapes(src.plan.tiles)
            emitted += tile_table.table_bytes(len(shapes), len(entries))
        assert emitted == plan.l2_tables_bytes
