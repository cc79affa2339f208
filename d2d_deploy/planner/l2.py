"""Static L2 plan: everything the program puts in L2, estimated from the plan.

The program's L2 is the activation arena (allocated at run time) plus the program image: the
resident weights, kappa/lambda and LUTs, the per-layer tile tables (codegen/tile_table.py:
exact sizes from the plan's tiles), and the code with the runtime's data, stacks and libraries.
Only the last is not known from the plan: it is the target's l2.code_reserve_bytes, an
ESTIMATE until a build measures it (codegen/program_image.py; `report --build`).

One address space, offsets from the start of the planned L2 region:
  [0, arena)            the activation arena: input_frame.0/.1 (the camera fills one while the
                        network reads the other: both live for the whole frame) and every other
                        activation tensor at a fixed offset;
  [arena, arena + W)    the weights, kappa/lambda and LUTs of every layer, resident.
The tile tables and the code reserve come on top. A tensor lives from its
producer to its last consumer (network outputs to the end), so skip connections stay alive
across the layers they jump. Offsets come from greedy-by-size placement: largest buffer first,
each at the lowest offset free of every placed buffer whose lifetime intersects its own.
Lower bound = code reserve + weights + tile tables + max over layers of the bytes alive during
that layer.
"""
from __future__ import annotations

from dataclasses import dataclass

from d2d_deploy.codegen.tile_table import count_shapes, table_bytes
from d2d_deploy.errors import BudgetError
from d2d_deploy.ir import IntGraph
from d2d_deploy.planner.tiler import layer_geometry
from d2d_deploy.planner.types import L2Buffer

INT32_BYTES = 4


@dataclass
class L2Plan:
    buffers: list[L2Buffer]
    capacity: int
    used: int
    lower_bound: int
    code_reserve: int
    weights_bytes: int
    arena_bytes: int
    tables_bytes: int  # tile shapes + tiles + layer descriptors of every layer
    live_bytes: list[int]  # activation + input-frame bytes alive during each layer
    peak_layer: str


def _align(n: int, a: int) -> int:
    return -(-n // a) * a


def weight_arrays(graph: IntGraph, layer) -> list[tuple[str, int]]:
    """(array name, bytes) of a layer's resident parameters, sizes by the integer contract."""
    geom = layer_geometry(graph, layer)
    c_out = geom.out_shape[2]
    arrays = []
    if geom.weight_bytes_per_channel:
        arrays.append(("weight", c_out * geom.weight_bytes_per_channel))
    if geom.kappa_lambda_bytes_per_channel:
        arrays += [("kappa", c_out * INT32_BYTES), ("lambda", c_out * INT32_BYTES)]
    if layer.op == "add":
        arrays += [("kappa", INT32_BYTES), ("kappa2", INT32_BYTES), ("lambda", INT32_BYTES)]
    if geom.lut_bytes:
        arrays.append(("lut", geom.lut_bytes))
    return [(f"{layer.name}.{name}", size) for name, size in arrays]


def lifetimes(graph: IntGraph) -> dict[str, tuple[int, int]]:
    """Tensor name -> (producer index, last reader index) for every layer output."""
    last_index = len(graph.layers) - 1
    spans = {layer.output: [i, i] for i, layer in enumerate(graph.layers)}
    for i, layer in enumerate(graph.layers):
        for name in layer.inputs:
            if name in spans:
                spans[name][1] = max(spans[name][1], i)
    for name in graph.outputs:
        if name in spans:
            spans[name][1] = last_index
    return {name: (a, b) for name, (a, b) in spans.items()}


def place_greedy_by_size(buffers: list[L2Buffer], align: int) -> int:
    """Set each buffer's offset (in place); returns the arena size in bytes."""
    placed: list[L2Buffer] = []
    for buf in sorted(buffers, key=lambda b: (-b.size, b.first, b.name)):
        busy = sorted((p.offset, p.offset + _align(p.size, align)) for p in placed
                      if p.first <= buf.last and buf.first <= p.last)
        offset = 0
        for start, stop in busy:
            if offset + buf.size <= start:
                break
            offset = max(offset, stop)
        buf.offset = offset
        placed.append(buf)
    return max((_align(b.offset + b.size, align) for b in buffers), default=0)


def tables_bytes(layer_plans) -> int:
    """Bytes of the C tile tables of every layer (exactly what codegen emits)."""
    return sum(table_bytes(count_shapes(lp.tiles), len(lp.tiles)) for lp in layer_plans)


def plan_l2(graph: IntGraph, target: dict, layer_plans, streamed: frozenset = frozenset(),
            spilled: frozenset = frozenset(), extra: tuple = (), check: bool = True) -> L2Plan:
    """Place every L2 buffer; with `check`, a network over the target's L2 is a BudgetError naming
    the peak layer. The L3 step (planner/l3.py) passes the layers whose params are `streamed`
    (no resident arrays), the activation tensors `spilled` to L3 (no arena buffer) and the
    `extra` arena buffers it needs (l3_stream slots, l3_stage buffers); the defaults are the
    plan without L3."""
    n_layers = len(graph.layers)
    align = target["l2"]["align_bytes"]
    frame = graph.tensor(graph.input).nbytes
    arena = [L2Buffer(f"input_frame.{k}", "input", 0, frame, -1, n_layers - 1) for k in (0, 1)]
    arena += [L2Buffer(name, "activation", 0, graph.tensor(name).nbytes, first, last)
              for name, (first, last) in lifetimes(graph).items() if name not in spilled]
    arena += list(extra)
    arena_bytes = place_greedy_by_size(arena, align)
    weights, offset = [], arena_bytes
    for layer in graph.layers:
        if layer.name in streamed:
            continue
        for name, size in weight_arrays(graph, layer):
            weights.append(L2Buffer(name, "weights", offset, size, -1, n_layers - 1))
            offset += _align(size, align)
    weights_bytes = offset - arena_bytes
    live = [sum(b.size for b in arena if b.first <= i <= b.last) for i in range(n_layers)]
    peak = max(range(n_layers), key=live.__getitem__)
    reserve = target["l2"]["code_reserve_bytes"]
    capacity = target["l2"]["total_bytes"]
    tables = tables_bytes(layer_plans)
    plan = L2Plan(arena + weights, capacity, reserve + arena_bytes + weights_bytes + tables,
                  reserve + weights_bytes + tables + live[peak], reserve, weights_bytes, arena_bytes, tables, live,
                  graph.layers[peak].name)
    if check and plan.used > capacity:
        raise BudgetError(over_budget_message(plan))
    return plan


def over_budget_message(plan: L2Plan, what: str = "activation arena") -> str:
    """'network needs ... B of L2 (parts; peak layer); capacity ..., ... B over' for an L2 plan."""
    peak = max(plan.live_bytes)
    return (f"network needs {plan.used:,} B of L2 (code reserve {plan.code_reserve:,} (ESTIMATE) + weights "
            f"{plan.weights_bytes:,} + tile tables {plan.tables_bytes:,} + {what} {plan.arena_bytes:,}; peak at layer "
            f"'{plan.peak_layer}' with {peak:,} B of live activations and frames); capacity {plan.capacity:,} B, "
            f"{plan.used - plan.capacity:,} B over")
