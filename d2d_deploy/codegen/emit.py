"""The codegen driver: IntGraph + NetworkPlan -> the files of a self-contained C project.

`generate(graph, plan)` returns {relative path: bytes}; `write_project` (project.py) puts
them on disk atomically. Python decides everything (kernel per layer, tile tables, L1
layouts, L2 offsets, DMA job bounds); the Jinja templates in templates/ only lay the
numbers out. The runtime and kernels (gap8_runtime/) are copied under runtime/, so the
project builds on its own. Output is a pure function of its inputs: sorted iteration, no
timestamps or absolute paths, so two runs give byte-identical files.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import jinja2
import numpy as np

import d2d_deploy
from d2d_deploy import gap_sdk, kernel_select
from d2d_deploy.codegen import tile_table
from d2d_deploy.codegen.gvsoc import gvsoc_context
from d2d_deploy.codegen.l3 import IMAGE_FILE, IMAGE_SECTION, POINTER_FIELDS, L3Project, l3_project, spilled_tensors
from d2d_deploy.codegen.layer_sources import LayerSource, c_ident, layer_sources
from d2d_deploy.codegen.weights import ConstArray, c_literal, layer_constants
from d2d_deploy.errors import D2DError
from d2d_deploy.ir import IntGraph, layer_macs
from d2d_deploy.planner.types import NetworkPlan
from d2d_deploy.runtime_build import BACKEND_DIRS, RUNTIME_DIR, RV32_L3_MEMORY_FLAGS, RV32_MEMORY_FLAGS

RUNTIME_DIRS = ("include", "src", "backends")
RUNTIME_SUFFIXES = (".c", ".h", ".S", ".ld", ".md")
MANIFEST_FORMAT = "d2d_deploy.codegen"


def graph_fingerprint(graph: IntGraph) -> str:
    """sha256 of everything that defines the integer network (names, shapes, ops, arrays)."""
    h = hashlib.sha256()

    def put(obj) -> None:
        # numpy scalars/arrays as plain numbers, so a graph and its ONNX round trip agree
        h.update(json.dumps(obj, sort_keys=True, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)).encode())

    put([graph.name, graph.input, list(graph.outputs)])
    for name in sorted(graph.tensors):
        t = graph.tensors[name]
        put([name, list(t.shape), t.dtype])
    for layer in graph.layers:
        put([layer.name, layer.op, list(layer.inputs), layer.output, layer.attrs, layer.shift,
             layer.out_lo, layer.out_hi])
        for arr in (layer.weight, layer.kappa, layer.kappa2, layer.lambda_, layer.lut):
            if arr is None:
                put(None)
            else:
                a = np.ascontiguousarray(arr)
                put([str(a.dtype), list(a.shape)])
                h.update(a.tobytes())
    return h.hexdigest()


@dataclass
class TensorEntry:
    index: int
    name: str
    offset: int  # L2 arena offset (the graph input: set per frame)
    nbytes: int
    dtype: str
    l3: bool = False  # spilled to L3 (no L2 buffer: network.c rebinds it per row group)


def _env() -> jinja2.Environment:
    return jinja2.Environment(loader=jinja2.PackageLoader("d2d_deploy", "templates"),
                              undefined=jinja2.StrictUndefined, keep_trailing_newline=True,
                              trim_blocks=True, lstrip_blocks=True, autoescape=False)


def _tensor_table(graph: IntGraph, plan: NetworkPlan) -> list[TensorEntry]:
    offsets = {b.name: b for b in plan.l2_buffers if b.kind in ("activation", "input")}
    entries = [TensorEntry(0, graph.input, 0, graph.tensor(graph.input).nbytes, graph.tensor(graph.input).dtype)]
    in_l3 = spilled_tensors(plan)
    for layer in graph.layers:
        if layer.output in in_l3:
            info = graph.tensor(layer.output)
            entries.append(TensorEntry(len(entries), layer.output, 0, info.nbytes, info.dtype, True))
            continue
        buf = offsets.get(layer.output)
        if buf is None:
            raise D2DError(f"plan: no L2 buffer for tensor '{layer.output}' (layer '{layer.name}'); re-plan for this model")
        info = graph.tensor(layer.output)
        if buf.size < info.nbytes:
            raise D2DError(f"plan: L2 buffer '{layer.output}' has {buf.size} B, the tensor needs {info.nbytes} B")
        entries.append(TensorEntry(len(entries), layer.output, buf.offset, info.nbytes, info.dtype))
    return entries


def _frame_offsets(graph: IntGraph, plan: NetworkPlan) -> list[int]:
    frames = {b.name: b for b in plan.l2_buffers if b.kind == "input"}
    try:
        return [frames[f"input_frame.{k}"].offset for k in (0, 1)]
    except KeyError:
        raise D2DError("plan: no L2 buffers input_frame.0/.1 for the camera frames; re-plan for this model") from None


# L2Buffer kinds inside the arena (the L3 stream slots and row-group stages are arena bytes too)
ARENA_KINDS = ("activation", "input", "l3_stream", "l3_stage")


def _arena_bytes(plan: NetworkPlan) -> int:
    ends = [b.offset + b.size for b in plan.l2_buffers if b.kind in ARENA_KINDS]
    return (max(ends) + 3) // 4 * 4


def c_string(text: str) -> str:
    """A C string literal: printable ASCII, quotes and backslashes escaped as JSON does (valid C)."""
    if not text.isascii() or not text.isprintable():
        raise D2DError(f"layer name {text!r}: only printable ASCII names can be emitted as C strings")
    return json.dumps(text)


def _kernel_function(graph: IntGraph, src: LayerSource) -> str:
    layer = src.layer
    in_dtypes = [graph.tensor(name).dtype for name in layer.inputs]
    return kernel_select.kernel_function(layer.op, layer.kernel, graph.in_shape(layer)[2], in_dtypes, layer.name)


def _plan_comment(src: LayerSource) -> list[str]:
    """The plan's tiling as text lines for the comment block at the top of a layer file."""
    u = src.plan.l1
    th, tw, tc = src.plan.tile_shape
    lines = [f"Plan: output tile {th} x {tw} x {tc} (H x W x C), {len(src.tiles)} tile(s), "
             f"{'double' if u.buffers == 2 else 'single'}-buffered",
             f"L1: {u.buffers} x (in {u.in_bytes} + out {u.out_bytes} + weights {u.weight_bytes} + "
             f"kappa/lambda {u.kappa_lambda_bytes}) + scratch {u.scratch_bytes} = {u.total} B "
             f"({src.l1.total} B with 4-byte alignment)",
             f"DMA: {src.plan.dma_bytes} B L2<->L1 per frame (plan)", "",
             " tile |  out rows   |  out cols   |  out ch   |   in rows   |   in cols   | pad t,l,b,r | loads"]
    for i, (t, row) in enumerate(zip(src.plan.tiles, src.tiles)):
        loads = ",".join(n for n, f in (("in", row.load_in), ("w", row.load_params)) if f) or "-"
        lines.append(f"{i:5d} | {t.out_h[0]:4d}..{t.out_h[1]:<5d}| {t.out_w[0]:4d}..{t.out_w[1]:<5d}| "
                     f"{t.out_c[0]:3d}..{t.out_c[1]:<4d}| {t.in_h[0]:4d}..{t.in_h[1]:<5d}| {t.in_w[0]:4d}..{t.in_w[1]:<5d}| "
                     f"{','.join(str(p) for p in t.pad):>11} | {loads}")
    return lines


def _layer_context(graph: IntGraph, src: LayerSource, consts: dict[str, ConstArray], tensor_index: dict[str, int],
                   n_cores: int) -> dict:
    layer = src.layer
    fn = _kernel_function(graph, src)
    padded = kernel_select.pads_input(layer.op, layer.kernel, graph.in_shape(layer)[2], layer.pad)
    add = {"kappa0": "0", "kappa1": "0", "lambda_": "0"}
    if layer.op == "add":
        add = {"kappa0": c_literal(int(layer.kappa[0])), "kappa1": c_literal(int(layer.kappa2[0])),
               "lambda_": c_literal(int(layer.lambda_[0]))}
    l1 = {f: list(getattr(src.l1, f)) + [0] * (2 - len(getattr(src.l1, f))) for f in ("kl", "w", "x0", "x1", "y")}
    l1["scratch"] = src.l1.scratch
    l1["total"] = src.l1.total
    sym = {k: (consts[k].name if k in consts else "NULL") for k in ("weight", "kappa", "lambda", "lut")}
    in_ids = [tensor_index[name] for name in layer.inputs] + [tensor_index[layer.inputs[0]]] * (2 - len(layer.inputs))
    shapes, entries = tile_table.compact(layer.name, src.tiles, src.plan.l1.buffers)
    return {
        "cid": src.cid, "name": layer.name.replace("*/", "* /"), "name_literal": c_string(layer.name), "op": layer.op,
        "in_shape": graph.in_shape(layer), "out_shape": graph.out_shape(layer),
        "kernel": layer.kernel if layer.op not in ("linear", "add") else (1, 1),
        "stride": layer.stride if layer.op not in ("linear", "add") else (1, 1),
        "pad": layer.pad, "macs": layer_macs(graph, layer),
        "comment": [f" * {line}" if line else " *" for line in _plan_comment(src)], "tiles": src.tiles, "shapes": shapes, "tile_entries": entries, "l1": l1, "buffers": src.plan.l1.buffers,
        "n_cores": n_cores, "n_inputs": len(layer.inputs),
        "in_ids": in_ids, "out_id": tensor_index[layer.output],
        "weight_sym": sym["weight"], "kappa_sym": sym["kappa"], "lambda_sym": sym["lambda"], "lut_sym": sym["lut"],
        "lut_bytes": consts["lut"].nbytes if "lut" in consts else 0, "w_row": src.weight_row, "shift": layer.shift, "lo": layer.out_lo,
        "hi": layer.out_hi, "add": add, "d_max_mm": int(layer.attrs.get("d_max_mm", 0)),
        "cell_px": int(layer.attrs.get("cell_px", 0)), "kernel_fn": fn,
        "wrapper": ("d2d_call_padded_" if padded else "d2d_call_") + fn[len("d2d_"):],
        "lands_padded": int(padded),
        "file": f"layer_{src.cid[1:]}.c",
    }


def _rv32_link_flags(ld_scripts: list[str], l3: L3Project | None) -> str:
    """The runtime's linker script if it has one, else picolibc's with the memory map of
    runtime_build (the one with room for an embedded L3 image when the project has one)."""
    if ld_scripts:
        return f"-T {ld_scripts[0]}"
    return " ".join(RV32_L3_MEMORY_FLAGS if l3 is not None else RV32_MEMORY_FLAGS)


def _rows_of(l3: L3Project | None, n_layers: int) -> list[int]:
    """Layer -> its row of network.c's row-group table, -1 = an ordinary layer."""
    rows = {r.layer: k for k, r in enumerate(l3.row_layers)} if l3 is not None else {}
    return [rows.get(i, -1) for i in range(n_layers)]


def _l3_context(l3: L3Project | None) -> dict | None:
    """network.c's L3 tables: one row per streamed layer (layer -> its row, -1 = none)."""
    if l3 is None:
        return None
    return {"streams": l3.streams, "fields": POINTER_FIELDS, "image_bytes": len(l3.image), "l3_bytes": l3.l3_bytes,
            "image_file": IMAGE_FILE, "image_section": IMAGE_SECTION, "row_layers": [_row_context(r) for r in l3.row_layers],
            "spilled": l3.spilled, "readback_bytes": l3.readback_bytes}


def _row_context(r) -> dict:
    """One row-group layer's C initializers: its groups and its (in0, in1, out) sides."""
    sides = [(-1, 0, 0, 0, 0) if side is None else (side.tensor, side.l3_addr, side.row_bytes, *side.stage)
             for side in (*r.inputs, r.output)]
    return {"layer": r.layer, "groups": r.groups, "sides": sides}


def dma_max_outstanding(target: dict) -> int:
    """The DMA's hardware transfer counters (dma.max_outstanding_transfers): the C loop's job
    ring has that many entries, so it never has more transfers in flight (d2d_runtime.h)."""
    n = target["dma"].get("max_outstanding_transfers")
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise D2DError(f"target '{target.get('name')}': dma.max_outstanding_transfers must be an integer >= 1, got {n!r}")
    return n


def runtime_files() -> dict[str, bytes]:
    """gap8_runtime's sources, as runtime/<dir>/... (sorted, sources only)."""
    root = RUNTIME_DIR
    out: dict[str, bytes] = {}

    def walk(node, rel: str) -> None:
        for child in sorted(node.iterdir(), key=lambda c: c.name):
            path = f"{rel}/{child.name}"
            if child.is_dir():
                walk(child, path)
            elif child.name.endswith(RUNTIME_SUFFIXES):
                out["runtime" + path] = child.read_bytes()

    for d in RUNTIME_DIRS:
        if (root / d).is_dir():
            walk(root / d, f"/{d}")
    if "runtime/include/d2d_runtime.h" not in out:
        raise D2DError(f"gap8_runtime not found in the installed package ({root}); reinstall d2d-deploy")
    return out


def _static_files() -> dict[str, bytes]:
    root = resources.files("d2d_deploy") / "templates" / "c"
    return {c.name: c.read_bytes() for c in sorted(root.iterdir(), key=lambda c: c.name) if c.name.endswith((".c", ".h"))}


def generate(graph: IntGraph, plan: NetworkPlan, model_name: str = "model.q.onnx") -> dict[str, bytes]:
    """All files of the project for `graph` tiled by `plan` (relative path -> content)."""
    srcs = layer_sources(graph, plan)
    tensors = _tensor_table(graph, plan)
    tensor_index = {t.name: t.index for t in tensors}
    l3 = l3_project(graph, plan, srcs, tensor_index)
    streamed = {s.layer: k for k, s in enumerate(l3.streams)} if l3 is not None else {}
    consts = layer_constants(graph, [s.cid for s in srcs])
    n_cores = int(plan.target["cores"])
    layers = [_layer_context(graph, s, consts[s.cid], tensor_index, n_cores) for s in srcs]
    for i in streamed:  # its params are in an L2 stream slot, set by network.c per run
        layers[i].update(weight_sym="NULL", kappa_sym="NULL", lambda_sym="NULL", lut_sym="NULL")
    runtime = runtime_files()
    backend_srcs = {b: sorted(p for p in runtime if p.startswith(tuple(f"runtime/backends/{d}/" for d in BACKEND_DIRS[b]))
                           and p.endswith((".c", ".S"))) for b in BACKEND_DIRS}
    common_srcs = sorted(p for p in runtime if p.startswith("runtime/src/") and p.endswith(".c"))
    ld_scripts = sorted(p for p in runtime if p.startswith("runtime/backends/rv32/") and p.endswith(".ld"))
    decode = [entry for entry in layers if entry["op"] == "decode"]
    ctx = {
        "version": d2d_deploy.__version__, "graph": graph, "model_name": Path(model_name).name,
        "fingerprint": graph_fingerprint(graph), "layers": layers, "tensors": tensors,
        "input_bytes": graph.tensor(graph.input).nbytes, "input_shape": graph.tensor(graph.input).shape,
        "frame_offsets": _frame_offsets(graph, plan), "arena_bytes": _arena_bytes(plan),
        "l1_bytes": max(s.l1.total for s in srcs),
        "dma_max_outstanding": dma_max_outstanding(plan.target),
        "arrays": [a for s in srcs if s.index not in streamed for _, a in sorted(consts[s.cid].items())],
        "l3": _l3_context(l3), "l3_stream_of": [streamed.get(s.index, -1) for s in srcs],
        "l3_rows_of": _rows_of(l3, len(srcs)),
        "l3_srcs": ["l3_image.c"] if l3 is not None else [],
        "decode": decode[-1] if decode else None, "n_cores": n_cores,
        "target": plan.target, "layer_files": [entry["file"] for entry in layers],
        "common_srcs": common_srcs, "backend_srcs": backend_srcs, "rv32_link_flags": _rv32_link_flags(ld_scripts, l3),
        "app_name": "d2d_" + c_ident(graph.name),
        "stacks_bytes": plan.target["l1"]["stacks_bytes"],
        "gap_sdk": {"commit": gap_sdk.SDK_COMMIT, "configs": sorted(gap_sdk.CONFIGS)},
    }
    ctx["gvsoc"] = gvsoc_context(plan.target, ctx["arena_bytes"], sum(a.nbytes for a in ctx["arrays"]), ctx["input_bytes"])
    env = _env()
    files: dict[str, bytes] = {}
    for name in ("network.h", "network.c", "weights.h", "weights.c", "main.c", "verify_main.c",
                 "Makefile", "Makefile.host", "Makefile.rv32", "Makefile.gvsoc", "README.md"):
        files[name] = env.get_template(name + ".j2").render(ctx).encode()
    layer_template = env.get_template("layer.c.j2")
    for entry in layers:
        files[entry["file"]] = layer_template.render({**ctx, "L": entry}).encode()
    if l3 is not None:
        files[IMAGE_FILE] = l3.image
        files["l3_image.c"] = env.get_template("l3_image.c.j2").render(ctx).encode()
    files.update(_static_files())
    files.update(runtime)
    files["manifest.json"] = (json.dumps(manifest(graph, plan, ctx, files), indent=1, sort_keys=True) + "\n").encode()
    return files


def manifest(graph: IntGraph, plan: NetworkPlan, ctx: dict, files: dict[str, bytes]) -> dict:
    """What verify needs to read the dumps back, and what produced the project."""
    return {
        "format": MANIFEST_FORMAT, "version": 1, "tool_version": d2d_deploy.__version__,
        "model": ctx["model_name"], "graph_fingerprint": ctx["fingerprint"], "graph_name": graph.name,
        "target": {k: plan.target.get(k) for k in ("name", "cores", "double_buffer", "op_point")},
        "l1_tile_budget_bytes": plan.target["l1"]["tile_budget_bytes"], "l1_bytes": ctx["l1_bytes"],
        "arena_bytes": ctx["arena_bytes"],
        "layers": [{"name": e["name"], "op": e["op"], "cid": e["cid"], "output": graph.layers[i].output,
                    "macs": e["macs"], "n_tiles": len(e["tiles"])} for i, e in enumerate(ctx["layers"])],
        "files": sorted(files),
        **({"l3": {"image": IMAGE_FILE, "image_bytes": ctx["l3"]["image_bytes"], "l3_bytes": ctx["l3"]["l3_bytes"],
                   "streamed_layers": [graph.layers[s.layer].name for s in ctx["l3"]["streams"]]}} if ctx["l3"] else {}),
    }
