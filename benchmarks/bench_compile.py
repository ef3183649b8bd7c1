"""Compile-time and core-count benchmark of partition + place + tables.

Prints, for DodgeNet on kapoho-bay (quantized by the real quantize stage when the torch.fx
frontend can trace models/dodgenet.py, else with random even weights) and for synthetic
networks of about 1e5 and 1e6 neurons on pohoiki-springs:

* compile seconds (partition, place, tables) and, as a baseline run in the same process, the
  seconds merely to list every synapse once (``qgraph.connections`` of every layer);
* cores used vs the lower bound (max over resources of ceil(total / per-core limit)) and vs
  the naive one-layer-per-core-block partition (sum over layers of ceil(n / compartments),
  which ignores every other limit, so the naive count is itself optimistic).

Run: ``.venv/bin/python benchmarks/bench_compile.py [--skip-1e6]``
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from snncompiler.allocator import reuse_large_allocations
from snncompiler.passes.partition import partition
from snncompiler.passes.place import place
from snncompiler.passes.tables_build import build_tables
from snncompiler.ir.qgraph import QuantizedGraph, connections
from snncompiler.target import Target, load_target

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the hand-built test networks live with the tests
from synthetic_nets import ConvSpec, DenseSpec, PoolSpec, build_qgraph, dodgenet_qgraph  # noqa: E402

SYNTHETIC = {
    "synthetic-1e5": ((2, 128, 128), [ConvSpec(3, 3, padding=1), PoolSpec(2), ConvSpec(8, 3, padding=1),
                                      PoolSpec(4), DenseSpec(256), DenseSpec(10)]),
    "synthetic-1e6": ((2, 512, 512), [ConvSpec(3, 3, padding=1), PoolSpec(2), ConvSpec(1, 3, padding=1),
                                      PoolSpec(8), DenseSpec(10)]),
}


def dodgenet() -> tuple[QuantizedGraph, str]:
    """DodgeNet quantized by the real stage if possible, else with random even weights."""
    try:
        import torch

        from snncompiler.frontends.model_files import import_definition
        from snncompiler.frontends.torch_fx import trace
        from snncompiler.passes.quantize import quantize
        module = import_definition(ROOT / "models" / "dodgenet.py")
        torch.manual_seed(0)
        graph = trace(module.build(), module.INPUT_SHAPE)
        return quantize(graph, load_target("kapoho-bay")).qgraph, "traced + quantize()"
    except Exception as exc:  # noqa: BLE001 - the benchmark falls back and says so
        return dodgenet_qgraph(), f"random even weights ({type(exc).__name__}: {exc})"


def compile_timed(qgraph: QuantizedGraph, target: Target):
    """``(partitioning, placement, seconds per stage)``: partition, place, tables, timed, with
    the allocator set as ``snnc compile`` sets it (``snncompiler/allocator.py``)."""
    reuse_large_allocations()
    start = time.perf_counter()
    parts = partition(qgraph, target)
    t_part = time.perf_counter()
    placement = place(parts, target)
    t_place = time.perf_counter()
    build_tables(qgraph, placement, target)
    return parts, placement, {"partition": t_part - start, "place": t_place - t_part,
                              "tables": time.perf_counter() - t_place}


def bench(name: str, qgraph: QuantizedGraph, target: Target) -> None:
    parts, placement, seconds = compile_timed(qgraph, target)
    t_tables = time.perf_counter()
    for layer in qgraph.layers:
        connections(layer)
    t_list = time.perf_counter() - t_tables
    compile_s = sum(seconds.values())
    naive = sum(-(-layer.n_neurons // target.chip.core.compartments) for layer in qgraph.layers)
    bound = parts.lower_bound
    n_neurons = sum(layer.n_neurons for layer in qgraph.layers)
    print(f"{name} on {target.name}: {n_neurons:,} neurons")
    print(f"  compile {compile_s:.2f} s (partition {seconds['partition']:.2f}, place "
          f"{seconds['place']:.2f}, tables {seconds['tables']:.2f}); listing the synapses once: {t_list:.2f} s "
          f"(ratio {compile_s / t_list:.2f}x)")
    print(f"  cores {parts.n_cores} vs lower bound {bound.cores} ({bound.binding}): "
          f"{parts.n_cores / bound.cores:.3f}x; naive one-layer-per-block {naive}: "
          f"{parts.n_cores / naive:.3f}x; chips {placement.n_chips_used}, inter-chip routes "
          f"{placement.inter_chip_routes:,} of {int(placement.traffic[:, 2].sum()):,}")
    for lp in parts.layers:
        print(f"    {lp.name:>4} {lp.kind:5} grid {lp.tiling.grid} pieces {len(lp.pieces):4d} binding {lp.binding}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-1e6", action="store_true", help="skip the 1e6-neuron network")
    args = parser.parse_args()
    qgraph, how = dodgenet()
    print(f"DodgeNet weights: {how}")
    bench("DodgeNet", qgraph, load_target("kapoho-bay"))
    springs = load_target("pohoiki-springs")
    for name, (shape, specs) in SYNTHETIC.items():
        if name == "synthetic-1e6" and args.skip_1e6:
            continue
        bench(name, build_qgraph(shape, specs), springs)


if __name__ == "__main__":
    main()
