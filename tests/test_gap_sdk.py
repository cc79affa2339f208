"""The generated GAP SDK project compiles against the GAP SDK's own headers (gap_sdk a23026507efe,
PulpOS v1 for GAP8), for the FCNN, for a network with every layer kind and for the FCNN with
L3 (params streamed from HyperRAM, activations spilled in row groups, the image in flash), with
XPULP=0 and 1, for the SDK board configs ai_deck and gapuino_v3.

The project's own Makefile runs, with RULES_DIR pointing at tests/gap_sdk_rules: a stand-in for
the SDK's pmsis_rules.mk that compiles each of APP_SRCS with APP_CFLAGS (-Wall -Wextra -Werror)
plus the SDK's GAP8 header flags (d2d_deploy/gap_sdk.py) and pmsis_checked.h, which makes an
ignored result of a PMSIS call that can fail an error. Nothing is linked or run (no GAP
toolchain). The SDK's headers declare static functions PulpOS never defines, which GCC reports
in every file (the SDK itself builds with -Wno-unused-function): those stay warnings, and any
warning located outside the SDK tree fails the test. The check is shown to fail on a misspelled
pi_* call, a wrong argument type, a missing include and an ignored pi_* result.

Under CI=true a missing SDK or cross compiler is an error, not a skip.
"""
from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

import random_graphs as testing
from rungs import rung_unavailable
from d2d_deploy import gap_sdk
from d2d_deploy.errors import BuildError
from random_graphs import GraphBuilder
from test_codegen_support import make_project

REPO = Path(__file__).resolve().parent.parent
RULES = Path(__file__).resolve().parent / "gap_sdk_rules"
CHECK_CFLAGS = ["-include", str(RULES / "pmsis_checked.h"), "-Wno-error=unused-function"]
L3_FCNN_L2 = 152 * 1024  # bytes: an L2 budget at which the FCNN streams params and spills activations



@pytest.fixture(scope="module")
def sdk() -> Path:
    for tool in ("riscv64-unknown-elf-gcc", "make"):
        if shutil.which(tool) is None:
            rung_unavailable(f"{tool} not found; run `make setup`")
    try:
        return gap_sdk.sdk_root(REPO)
    except BuildError as exc:
        rung_unavailable(str(exc))


def all_ops_graph(seed: int = 0):
    """Every layer kind codegen supports, in one network: single-channel, 3x3 strided and 1x1
    conv, depthwise, residual add, max and average pool, int8 activations, a decode head and a
    global-average-pool + linear branch."""
    b = GraphBuilder("all_ops", (24, 24, 1), seed)
    x = b.conv("conv_c1", b.input, 8)
    x = b.conv("conv_s2", x, 8, stride=(2, 2))
    y = b.dwconv("dw", x)
    y = b.conv("pw", y, 8, kernel=(1, 1))
    x = b.add("add", x, y)
    x = b.maxpool("maxpool", x, (2, 2), (2, 2))
    x = b.avgpool("avgpool", x, (3, 3), (1, 1), pad=(1, 1, 1, 1))
    s = b.conv("conv_s8", x, 8, dtype="int8", relu=False)
    s = b.dwconv("dw_s8", s, dtype="int8", relu=False)
    head = b.conv("head", s, 3, kernel=(1, 1), dtype="int8", relu=False)
    dec = b.decode("decode", head, cell_px=4)
    g = b.global_avgpool("gap", x)
    fc = b.linear("fc", g, 5, dtype="int8", relu=False)
    meta = {"input_scale": 1.0 / 255.0, "source": "tests/test_gap_sdk.py", "seed": seed,
            "decode": {"d_max_mm": 5000, "cell_px": 4, "outputs": ["u_q8", "v_q8", "d_mm", "led_u8"]}}
    return b.build([dec, fc], meta)


def sdk_make(project: Path, sdk_root: Path, config: str, xpulp: int, target: str = "all") -> subprocess.CompletedProcess:
    build = f"build-sdk-{config}-xpulp{xpulp}"
    args = ["make", "-s", "-j2", f"RULES_DIR={RULES}", f"XPULP={xpulp}", f"BUILD={build}",
            "SDK_CFLAGS=" + " ".join(gap_sdk.sdk_cflags(sdk_root, config)), "CHECK_CFLAGS=" + " ".join(CHECK_CFLAGS)]
    return subprocess.run(args + ([target] if target == "all" else [f"{build}/{target}"]), cwd=project,
                          capture_output=True, text=True, timeout=900)


def our_diagnostics(output: str, sdk_root: Path) -> list[str]:
    """Warning and error lines not located in the SDK's own headers."""
    root = str(Path(sdk_root).resolve())
    return [line for line in output.splitlines()
            if re.search(r"\b(warning|error):", line) and not line.startswith(root)]


@pytest.fixture(scope="module")
def projects(tmp_path_factory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("gap_sdk")
    return {"fcnn": make_project(tmp / "fcnn", testing.fcnn_like_graph(seed=0)),
            "all_ops": make_project(tmp / "all_ops", all_ops_graph(), {"l1": 4096}),
            # L3: every layer's params streamed and activations spilled in row groups (issue 12)
            "fcnn_l3": make_project(tmp / "fcnn_l3", testing.fcnn_like_graph(seed=0), {"l2": L3_FCNN_L2})}


def test_all_ops_graph_covers_every_layer_kind():
    from d2d_deploy.ir import OPS

    assert {layer.op for layer in all_ops_graph().layers} == set(OPS)


@pytest.mark.parametrize("net,config,xpulp", [
    ("fcnn", "ai_deck", 0), ("fcnn", "ai_deck", 1), ("fcnn", "gapuino_v3", 0), ("fcnn", "gapuino_v3", 1),
    ("all_ops", "ai_deck", 0), ("all_ops", "ai_deck", 1), ("fcnn_l3", "ai_deck", 0), ("fcnn_l3", "ai_deck", 1)])
def test_project_compiles_against_the_sdk_headers(sdk, projects, net, config, xpulp):
    project = projects[net]
    proc = sdk_make(project, sdk, config, xpulp)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, "\n".join(our_diagnostics(out, sdk) or out.splitlines()[-30:])
    assert our_diagnostics(out, sdk) == []
    srcs = re.search(r"APP_SRCS = (.*?)\n\n", (project / "Makefile").read_text(), re.S).group(1)
    sources = [s for s in srcs.replace("\\", " ").split() if s.endswith(".c")]
    objects = sorted(str(p.relative_to(project / f"build-sdk-{config}-xpulp{xpulp}"))
                     for p in (project / f"build-sdk-{config}-xpulp{xpulp}").rglob("*.o"))
    assert objects == sorted(s[:-2] + ".o" for s in sources)  # every C file of the project, once
    assert {"main.c", "network.c", "d2d_exec.c", "runtime/backends/pmsis/d2d_runtime_pmsis.c"} <= set(sources)


INJECTED = [
    pytest.param("pi_cluster_open(&cluster_dev)", "pi_cluster_opn(&cluster_dev)",
                 r"implicit declaration of function 'pi_cluster_opn'", id="misspelled-pi-call"),
    pytest.param("pi_cl_l1_malloc(&cluster_dev, CLUSTER_STACKS_BYTES)", "pi_cl_l1_malloc(cluster_dev, CLUSTER_STACKS_BYTES)",
                 r"incompatible type for argument 1 of 'pi_cl_l1_malloc'", id="wrong-argument-type"),
    pytest.param('#include "network.h"\n', "", r"error: 'D2D_\w+' undeclared", id="missing-include"),
    pytest.param("if (pi_cluster_send_task_to_cl(&cluster_dev, &task) != 0) {",
                 "pi_cluster_send_task_to_cl(&cluster_dev, &task);\n    if (status < 0) {",
                 r"ignoring return value of 'pi_cluster_send_task_to_cl'", id="ignored-result"),
]


@pytest.mark.parametrize("old,new,message", INJECTED)
def test_the_check_fails_on_an_injected_error(sdk, projects, tmp_path, old, new, message):
    project = tmp_path / "broken"
    shutil.copytree(projects["fcnn"], project, ignore=shutil.ignore_patterns("build-*"))
    main = (project / "main.c").read_text()
    assert main.count(old) == 1
    (project / "main.c").write_text(main.replace(old, new))
    proc = sdk_make(project, sdk, "ai_deck", 0, target="main.o")
    errors = our_diagnostics(proc.stdout + proc.stderr, sdk)
    assert proc.returncode != 0 and any(re.search(message, line) for line in errors), "\n".join(errors)


def test_the_l3_project_uses_the_sdk_l3_path(projects):
    """The pmsis build of an L3 project: the image goes to flash, not into the program; network.c
    streams and runs row groups; the HyperRAM / flash calls are in the compiled runtime."""
    project = projects["fcnn_l3"]
    makefile, network = (project / "Makefile").read_text(), (project / "network.c").read_text()
    assert "READFS_FILES += l3_image.bin" in makefile and "l3_image.c" not in makefile
    assert (project / "l3_image.bin").stat().st_size > 0
    assert "d2d_l3_init()" in network and "l3_run_rows(L, &l3_rows" in network
    runtime = (project / "runtime/backends/pmsis/d2d_runtime_pmsis.c").read_text()
    for call in ("pi_hyper_open(", "pi_hyperram_alloc(", "rt_fs_open(", "pi_cl_hyper_read(", "pi_cl_hyper_write("):
        assert call in runtime


def test_the_check_fails_on_a_misspelled_l3_call(sdk, projects, tmp_path):
    project = tmp_path / "broken_l3"
    shutil.copytree(projects["fcnn_l3"], project, ignore=shutil.ignore_patterns("build-*"))
    runtime = project / "runtime/backends/pmsis/d2d_runtime_pmsis.c"
    text = runtime.read_text()
    assert text.count("pi_cl_hyper_read(&l3_ram") == 1
    runtime.write_text(text.replace("pi_cl_hyper_read(&l3_ram", "pi_cl_hyper_rd(&l3_ram"))
    proc = sdk_make(project, sdk, "ai_deck", 0, target="runtime/backends/pmsis/d2d_runtime_pmsis.o")
    errors = our_diagnostics(proc.stdout + proc.stderr, sdk)
    assert proc.returncode != 0 and any("implicit declaration of function 'pi_cl_hyper_rd'" in e for e in errors), errors


def test_main_zero_initialises_the_pmsis_structs(projects):
    """pi_cluster_task() leaves completion_callback, stack_allocated and next to the caller
    (PulpOS v1 reads them); GreenWaves' examples write = {0} and conf.id = 0."""
    main = (projects["fcnn"] / "main.c").read_text()
    for decl in ("struct pi_device cluster_dev = {0};", "struct pi_cluster_conf conf = {0};",
                 "struct pi_cluster_task task = {0};"):
        assert decl in main
    assert re.search(r"pi_cluster_conf_init\(&conf\);\s*conf\.id = 0;", main)
    assert not re.search(r"pmsis_l1_malloc|^\s*struct pi_\w+ \w+;", main, re.M)  # no bare struct, no macro API


def test_makefile_and_readme_carry_the_sdk_facts(projects):
    makefile = (projects["fcnn"] / "Makefile").read_text()
    flags = re.search(r"APP_CFLAGS \+= (.*?)\n(?!\t)", makefile, re.S).group(1)
    assert all(f in flags.split() for f in ("-Wall", "-Wextra", "-Werror", "-fno-strict-aliasing",
                                            "-DD2D_DMA_MAX_OUTSTANDING=16"))
    readme = (projects["fcnn"] / "README.md").read_text()
    assert "make clean all run io=uart" in readme and gap_sdk.SDK_COMMIT in readme
    assert "ai_deck, gapuino_v3" in readme and "Not run on silicon." in readme
