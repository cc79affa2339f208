"""The compile driver: the toolchain's passes in order, over named artifacts, each result checked.

    pass        reads                    writes         module
    capture     model                    float_graph    quant/capture.py (torch.fx; BN folded by quant/fold.py)
    calibrate   float_graph, frames      qnet, stats    quant/calibrate.py (activation scales)
    int_params  qnet                     proofs         quant/int_params.py (kappa, lambda, shift + int32 proof)
    qat         qnet, data               qnet, proofs   the task's train_qat hook (d2d_deploy/plugins.py), then int_params
    lower       qnet, proofs             graph          quant/lower.py (the IntGraph of d2d_deploy/ir.py)
    plan        graph, target            plan           planner/plan.py (L1 tiles, L2 placement, cost ESTIMATE)
    codegen     graph, plan              files          codegen/emit.py (the C project, {path: bytes})

`front_end` runs capture..lower (quant/api.py calls it: `d2d-deploy quantize`), `back_end` runs
plan..codegen (`d2d-deploy codegen`, `report` runs plan), `compile_model` all of them. After each
pass `check` looks at what it wrote: the float graph's wiring, every requantizing layer's proof
below 2^31, the IntGraph against the IR (onnx_io.validate.graph_problem), the plan against the
graph (codegen.layer_sources.check_plan), the project's manifest against the graph. A failed check
is a PassError naming the pass: a toolchain bug, never silently passed on.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field

from d2d_deploy.errors import D2DError
from d2d_deploy.ir import IntGraph

PASSES = ("capture", "calibrate", "int_params", "qat", "lower", "plan", "codegen")


class PassError(D2DError):
    """A pass wrote an artifact that fails its check (a bug of that pass)."""


@dataclass
class Artifacts:
    """What the passes have written so far, by name (None: not run)."""

    float_graph: object = None  # quant.capture.FloatGraph
    qnet: object = None  # quant.fakequant.QuantNet, fake-quant mode after int_params
    stats: dict | None = None  # calibration per tensor
    proofs: dict | None = None  # layer name -> quant.int_params.LayerProof (after QAT if any)
    ptq_proofs: dict | None = None  # before QAT, when QAT ran
    ptq_graph: IntGraph | None = None  # the IntGraph before QAT, when QAT ran
    qat_history: object = None
    graph: IntGraph | None = None
    plan: object = None  # planner.types.NetworkPlan
    files: dict[str, bytes] | None = None
    passes: list[str] = field(default_factory=list)  # the passes run, in order


def _float_graph_problem(g) -> str | None:
    known = {"input"}  # the graph input, as QuantNet names it
    for layer in g.layers:
        missing = [t for t in layer.inputs if t not in known]
        if missing:
            return f"layer '{layer.name}' reads {missing[0]}, which no earlier layer writes"
        if layer.output not in g.tensors:
            return f"layer '{layer.name}' writes '{layer.output}', which has no tensor entry"
        known.add(layer.output)
    absent = [o for o in g.outputs if o not in known]
    return f"output '{absent[0]}' is not written by any layer" if absent else None


def _scales_problem(art: Artifacts) -> str | None:
    for q in art.qnet.qlayers:
        if not (q.s_out and q.s_out > 0 and len(q.s_in) == len(q.inputs) and all(s > 0 for s in q.s_in)):
            return f"layer '{q.name}' has no positive scale for its inputs or output"
    return None


def _proof_problem(art: Artifacts) -> str | None:
    from d2d_deploy.quant.requant import INT32_LIMIT

    for q in art.qnet.qlayers:
        if q.op == "maxpool":
            continue
        proof = art.proofs.get(q.name)
        if proof is None or q.shift != proof.shift:
            return f"layer '{q.name}' has no proof for its shift"
        if proof.worst_bound >= INT32_LIMIT:
            return f"layer '{q.name}': bound {proof.worst_bound} is not below 2^31"
    return None


def check(name: str, art: Artifacts) -> None:
    """Check what pass `name` wrote into `art`; raise PassError naming the pass."""
    problem = None
    if name == "capture":
        problem = _float_graph_problem(art.float_graph)
    elif name == "calibrate":
        problem = _scales_problem(art)
    elif name in ("int_params", "qat"):
        problem = _proof_problem(art)
    elif name == "lower":
        from d2d_deploy.onnx_io.validate import graph_problem

        problem = graph_problem(art.graph)
    elif name == "plan":
        from d2d_deploy.codegen.layer_sources import check_plan

        check_plan(art.graph, art.plan)  # raises D2DError naming the layer
    elif name == "codegen":
        from d2d_deploy.codegen.emit import graph_fingerprint

        manifest = json.loads(art.files["manifest.json"])
        listed = sorted(set(art.files) - {"manifest.json"})  # the manifest lists the files beside it
        if manifest["graph_fingerprint"] != graph_fingerprint(art.graph) or listed != manifest["files"]:
            problem = "the project's manifest does not describe this graph and these files"
    if problem:
        raise PassError(f"after pass {name}: {problem}")
    art.passes.append(name)


def front_end(model, input_shape, name: str, frames, input_scale: float, method: str, qat=None,
              meta=None, progress: bool = True) -> Artifacts:
    """capture -> calibrate -> int_params [-> qat -> int_params] -> lower.

    frames() -> uint8 [N, H, W, C], called after capture; qat: None, or qat(qnet) -> history (the
    task's fine-tuning); meta(qnet) -> graph.meta.
    """
    from d2d_deploy.quant.calibrate import calibrate
    from d2d_deploy.quant.capture import capture
    from d2d_deploy.quant.fakequant import QuantNet
    from d2d_deploy.quant.int_params import derive_params
    from d2d_deploy.quant.lower import to_intgraph

    art = Artifacts()
    art.float_graph = capture(model, input_shape, name)
    check("capture", art)
    art.qnet = QuantNet(art.float_graph, model)
    art.stats = calibrate(art.qnet, frames(), input_scale, method, progress=progress)
    check("calibrate", art)
    art.proofs = derive_params(art.qnet)
    art.qnet.mode = "fake"
    check("int_params", art)
    if qat is not None:
        art.ptq_proofs = art.proofs
        art.ptq_graph = to_intgraph(art.qnet, art.proofs, {})
        art.qat_history = qat(art.qnet)
        art.proofs = derive_params(art.qnet)  # the fine-tuned weights get new integer parameters
        check("qat", art)
    art.graph = to_intgraph(art.qnet, art.proofs, meta(art.qnet) if meta is not None else {})
    check("lower", art)
    return art


def back_end(graph: IntGraph, target: dict | None = None, plan=None, model_name: str = "model.q.onnx",
             codegen: bool = True, art: Artifacts | None = None) -> Artifacts:
    """plan (unless a plan is given, e.g. from plan.json) -> codegen (unless codegen=False)."""
    from d2d_deploy.codegen.emit import generate
    from d2d_deploy.planner.plan import plan_network

    art = art or Artifacts()
    art.graph = graph
    art.plan = plan if plan is not None else plan_network(graph, target)
    check("plan", art)
    if codegen:
        art.files = generate(graph, art.plan, model_name=model_name)
        check("codegen", art)
    return art


def compile_model(model, calib="random", target: dict | None = None, **quantize_options) -> Artifacts:
    """The whole pipeline for a torch model (or checkpoint path): quant.api.quantize_model, then back_end."""
    from d2d_deploy.quant.api import quantize_model
    from d2d_deploy.targets import load_target

    result = quantize_model(model, calib, **quantize_options)
    return back_end(result.graph, target if target is not None else load_target("gap8"), art=result.artifacts)
