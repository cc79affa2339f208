"""PULP-NN (../shared/third_party/pulp-nn/32bit, compiled from there) next to our kernels on
one planned tile of each uint8 conv layer, on GVSoC gap8_revc, 8 cores, same L1 data.

For each conv layer whose output is uint8 with the ReLU range [0, 255] (PULP-NN's
pulp_nn_bn_quant_u8 is then our requantization exactly): the plan's first tile (its input
window and padding; where that tile plus the bench's second output buffer and PULP-NN's im2col
buffer overflow the L1 tile budget, the first tile of the layer planned at the largest smaller
L1 budget that leaves room for them), random input, the layer's weights / kappa / lambda / shift for the
tile's channels. A tile of a layer whose input lands padded (kernel_select.pads_input: the 3x3
convs with C_in % 4 == 0) is given to both libraries as the tile loop lands it, in its padded
layout with zero padding and no padding left to apply: the windows our kernel computes in
production (the tile loop's zeroing of that padding, its own fork, is not in the figure).
pulpnn_shim/pulpnn_bench.c runs our d2d_conv2d_u8_s8 / d2d_conv1x1_u8_s8 and PULP-NN's pulp_nn_conv_Ho_parallel / pulp_nn_pointwise_Ho_parallel on it; both outputs
are checked against d2d_deploy.sim (conv_acc + requantize); cycles are core 0's over the
second of two runs of the fork (the first warms the instruction cache).
What the comparison leaves out: PULP-NN was tuned for the PULP GCC, whose hardware loops and
post-increment loads Debian's GCC does not generate (here its builtins go through our .insn
shim); its im2col copies are in its cycles, ours has none; only one tile per layer.
"""
from __future__ import annotations

import os
import subprocess
from pathlib import Path

import numpy as np

from d2d_deploy import kernel_select, sim
from d2d_deploy.planner.plan import plan_layer
from d2d_deploy.verify import gvsoc as verify_gvsoc

SHARED = Path(os.environ.get("D2D_SHARED") or Path(__file__).resolve().parents[1].parent / "shared")
PULPNN = SHARED / "third_party" / "pulp-nn" / "32bit"
SHIM = Path(__file__).resolve().parent / "pulpnn_shim"
CORES = 8  # pulpnn_bench.c forks 8 cores
PULPNN_SOURCES = ("pulp_nn_utils.c", "pulp_nn_matmul.c", "pulp_nn_conv_Ho_parallel.c", "pulp_nn_pointwise_Ho_parallel.c")


def _c_array(ctype: str, name: str, values) -> str:
    body = ", ".join(str(int(v)) for v in np.asarray(values).ravel())
    return f"static const {ctype} {name}[] __attribute__((aligned(4))) = {{{body}}};\n"


def _align4(n: int) -> int:
    return -(-n // 4) * 4


def bench_input_shape(graph, layer, tile) -> tuple[int, int, int]:
    """HxWxC of the input the bench gives both libraries: the tile's window, padded if it lands so."""
    (h0, h1), (w0, w1), (pt, pl, pb, pr) = tile.in_h, tile.in_w, tile.pad
    if not kernel_select.tile_lands_padded(layer, graph.in_shape(layer)[2], tile.pad):
        pt = pl = pb = pr = 0
    return h1 - h0 + pt + pb, w1 - w0 + pl + pr, graph.in_shape(layer)[2]


def bench_l1_bytes(graph, layer, tile) -> int:
    """L1 bytes pulpnn_shim/pulpnn_bench.c allocates for a tile (its `total`)."""
    (c0, c1), (oh0, oh1), (ow0, ow1) = tile.out_c, tile.out_h, tile.out_w
    cin, (kh, kw), cout = graph.in_shape(layer)[2], layer.kernel, c1 - c0
    return (_align4(int(np.prod(bench_input_shape(graph, layer, tile)))) + _align4(cout * kh * kw * cin) + 8 * cout
            + 2 * _align4((oh1 - oh0) * (ow1 - ow0) * cout) + _align4(2 * 8 * cin * kh * kw))


def bench_tile(graph, layer, lp, target: dict):
    """The layer's first planned tile, re-planned at smaller L1 budgets until the bench's buffers fit."""
    budget = target["l1"]["tile_budget_bytes"]
    tile = lp.tiles[0]
    while bench_l1_bytes(graph, layer, tile) > budget:
        smaller = bench_l1_bytes(graph, layer, tile) - budget
        lp = plan_layer(graph, layer, {**target, "l1": {**target["l1"], "tile_budget_bytes": lp.l1.total - smaller}})
        tile = lp.tiles[0]
    return tile


def cases(graph, plan, seed: int = 0) -> list[dict]:
    rng = np.random.default_rng(seed)
    out = []
    for layer, lp in zip(graph.layers, plan.layers):
        if layer.op != "conv" or (layer.out_lo, layer.out_hi) != (0, 255) or graph.tensor(layer.inputs[0]).dtype != "uint8":
            continue
        t = bench_tile(graph, layer, lp, plan.target)
        (h0, h1), (w0, w1), (c0, c1) = t.in_h, t.in_w, t.out_c
        cin = graph.in_shape(layer)[2]
        x = rng.integers(0, 256, (h1 - h0, w1 - w0, cin), dtype=np.uint8)
        pad = tuple(t.pad)
        if kernel_select.tile_lands_padded(layer, cin, t.pad):
            x = np.pad(x, ((pad[0], pad[2]), (pad[1], pad[3]), (0, 0)))
            pad = (0, 0, 0, 0)
        assert x.shape == bench_input_shape(graph, layer, t)
        w = np.asarray(layer.weight)[c0:c1]
        kappa, lambda_ = np.asarray(layer.kappa)[c0:c1], np.asarray(layer.lambda_)[c0:c1]
        acc = sim.conv_acc(x[None].astype(np.int64), w, layer.kernel, layer.stride, pad)
        want = sim.requantize(acc, kappa, lambda_, layer.shift, 0, 255, layer.name)[0].astype(np.uint8)
        out.append({"layer": layer.name, "x": x, "w": w, "kappa": kappa, "lambda": lambda_, "shift": layer.shift,
                    "kernel": tuple(layer.kernel), "stride": tuple(layer.stride), "pad": pad, "want": want,
                    "padded_input": pad != tuple(t.pad),
                    "macs": int(want.size) * int(np.prod(layer.kernel)) * cin})
    return out


def write_cases(path: Path, items: list[dict]) -> None:
    text = ["/* generated by bench/pulpnn_compare.py */\n#include \"d2d_kernels.h\"\n"]
    for k, c in enumerate(items):
        text += [_c_array("uint8_t", f"in{k}", c["x"]), _c_array("int8_t", f"w{k}", c["w"]),
                 _c_array("int32_t", f"kappa{k}", c["kappa"]), _c_array("int32_t", f"lambda{k}", c["lambda"])]
    text.append("typedef struct { d2d_tile_geom_t g; const uint8_t *in; const int8_t *w; const int32_t *kappa, *lambda; "
                "int32_t shift; int pointwise; } bench_case_t;\n")
    text.append(f"#define N_CASES {len(items)}\nstatic const bench_case_t cases[] = {{\n")
    for k, c in enumerate(items):
        (ih, iw, ic), (oh, ow, oc) = c["x"].shape, c["want"].shape
        (kh, kw), (sh, sw), (pt, pl, pb, pr) = c["kernel"], c["stride"], c["pad"]
        text.append(f"  {{{{{ih}, {iw}, {ic}, {oh}, {ow}, {oc}, {kh}, {kw}, {sh}, {sw}, {pt}, {pl}, {pb}, {pr}}}, "
                    f"in{k}, w{k}, kappa{k}, lambda{k}, {c['shift']}, {int(c['kernel'] == (1, 1))}}},\n")
    text.append("};\n")
    path.write_text("".join(text))


def run(project: Path, graph, plan) -> list[dict]:
    """Build the bench in a copy of the generated project (its Makefile.gvsoc flags and runtime)
    and run it; returns per case the cycles of both and whether each output is exact."""
    items = cases(graph, plan)
    write_cases(project / "pulpnn_cases.h", items)
    (project / "pulpnn_bench.c").write_text((SHIM / "pulpnn_bench.c").read_text())
    backend = sorted(str(p.relative_to(project)) for p in (project / "runtime/backends/gvsoc").iterdir() if p.suffix in (".c", ".S"))
    kernels = sorted(str(p.relative_to(project)) for p in (project / "runtime/src").glob("*.c"))
    build = project / "build-pulpnn"
    build.mkdir(exist_ok=True)
    flags = (project / "build-gvsoc/cflags").read_text().split() + (project / "build-gvsoc/layout").read_text().split()
    objs = []
    for src in PULPNN_SOURCES:  # PULP-NN from ../shared, with our shim pmsis.h
        obj = build / (src + ".o")
        subprocess.run(["riscv64-unknown-elf-gcc", *[f for f in flags if f != "-Werror"], "-flax-vector-conversions",
                        f"-DNUM_CORES={CORES}", f"-I{SHIM}", f"-I{PULPNN / 'include'}", "-c", str(PULPNN / "src" / src), "-o", str(obj)],
                       cwd=project, check=True, capture_output=True)
        objs.append(str(obj))
    proc = subprocess.run(["make", "-s", "-f", "Makefile.gvsoc", "BUILD=build-pulpnn", f"SRCS=pulpnn_bench.c {' '.join(kernels + backend)}",
                    f"EXTRA_OBJS={' '.join(objs)}", f"EXTRA_CFLAGS=-I{SHIM} -I{PULPNN / 'include'} {(project / 'build-gvsoc/layout').read_text().strip()}"],
                   cwd=project, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"PULP-NN bench build failed: {(proc.stderr or proc.stdout)[-800:]}")
    elf = build / "prog.elf"
    proc = subprocess.run([str(verify_gvsoc.launcher()), f"--work-dir={build / 'gvsoc'}", "run", "--image", "--flash",
                           "--exec", f"--binary={elf}"], capture_output=True, text=True, timeout=600)
    if proc.returncode != 0:
        raise SystemExit(f"PULP-NN bench failed (exit {proc.returncode}): {proc.stdout[-500:]}")
    results = []
    for line in proc.stdout.splitlines():
        f = line.split()
        if f[:2] != ["D2D", "C"]:
            continue
        c = items[int(f[2])]
        want = c["want"].tobytes()
        results.append({"layer": c["layer"], "tile": "x".join(map(str, c["want"].shape)), "macs": c["macs"],
                        "input": "padded" if c["padded_input"] else "tile",
                        "ours_cycles": int(f[3]), "pulpnn_cycles": int(f[4]), "ours_instr_max": int(f[5]),
                        "ours_exact": bytes.fromhex(f[6]) == want, "pulpnn_exact": bytes.fromhex(f[7]) == want})
    if len(results) != len(items):
        raise SystemExit(f"PULP-NN bench: {len(results)} of {len(items)} cases reported: {proc.stdout[-500:]}")
    return results


def render(results: list[dict]) -> list[str]:
    lines = ["PULP-NN vs d2d kernels, one planned tile per layer, 8 cores, GVSoC gap8_revc (cycles of the fork; "
             "input: the tile's window, or padded as the tile loop lands it; instr/MAC: our busiest core's instructions per MAC of "
             "its share):",
             f"{'layer':<8}{'out tile':>12}{'input':>8}{'MAC':>10}{'d2d cycles':>12}{'MAC/cyc':>9}{'instr/MAC':>11}{'exact':>7}"
             f"{'PULP-NN cycles':>16}{'MAC/cyc':>9}{'exact':>7}{'PULP-NN/d2d':>13}"]
    for r in results:
        lines.append(f"{r['layer']:<8}{r['tile']:>12}{r['input']:>8}{r['macs']:>10,}{r['ours_cycles']:>12,}"
                     f"{r['macs'] / r['ours_cycles']:>9.2f}{r['ours_instr_max'] / (r['macs'] / CORES):>11.3f}"
                     f"{'yes' if r['ours_exact'] else 'NO':>7}"
                     f"{r['pulpnn_cycles']:>16,}{r['macs'] / r['pulpnn_cycles']:>9.2f}{'yes' if r['pulpnn_exact'] else 'NO':>7}"
                     f"{r['pulpnn_cycles'] / r['ours_cycles']:>13.2f}")
    return lines
