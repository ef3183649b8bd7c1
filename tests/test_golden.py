"""Golden files: fixed models and inputs, committed expected placements and outputs.

``tests/golden/<model>/<target>/output.json`` holds, per sample, the steps at which each
output neuron spiked, plus every layer's spike count; ``placement.json`` (DodgeNet on
kapoho-bay) the compiler's placement: every layer piece's tile, chip, core and compartment
range, and every core's use of every resource. Both are deterministic JSON (sorted keys), the
outputs those of the reference simulator over the compiler's tables. They are rewritten only
with ``pytest tests/test_golden.py --regen-golden`` (or ``SNNC_REGEN_GOLDEN=1``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

import snncompiler.nn as snn
from conftest import active_dodgenet
from snncompiler.artifact.placement_doc import placement_doc
from snncompiler.frontends.torch_fx import trace
from snncompiler.passes.partition import partition
from snncompiler.passes.place import place
from snncompiler.passes.quantize import quantize
from snncompiler.passes.tables_build import build_tables
from snncompiler.sim.quantized import with_drain
from snncompiler.sim.reference import load_program, simulate_tables
from snncompiler.target import load_target

GOLDEN = Path(__file__).resolve().parent / "golden"


def dodgenet_case(dodgenet):
    model = active_dodgenet(dodgenet)
    x = dodgenet.example_input(steps=30, batch=2, rate=0.06, seed=7).numpy().astype(np.int64)
    return model, dodgenet.INPUT_SHAPE, x


def small_case(_):
    torch.manual_seed(1)
    model = nn.Sequential(snn.Conv2d(2, 4, 3, stride=2, padding=1), snn.CubaLIF(refractory_steps=2),
                          snn.AvgPool2d(2), snn.CubaLIF(bias_shape=(4, 2, 2)), snn.Flatten(),
                          snn.Linear(16, 3), snn.CubaLIF())
    with torch.no_grad():
        model[0].weight.mul_(4.0)
        model[3].bias.uniform_(0.0, 0.05)
        model[5].weight.mul_(5.0)
    rng = np.random.default_rng(11)
    x = (rng.random((30, 3, 2, 8, 8)) < 0.3).astype(np.int64)
    return model, (2, 8, 8), x


def golden_record(run, steps: int) -> dict:
    out = run.spikes[run.output_name]
    return {"steps": steps, "output_layer": run.output_name,
            "layer_spike_counts": {k: int(v.sum()) for k, v in run.spikes.items()},
            "output_spike_steps": [{str(n): np.flatnonzero(out[:, b, n]).tolist()
                                    for n in range(out.shape[2])} for b in range(out.shape[1])]}


def check_golden(path: Path, record: dict, regen: bool) -> None:
    """Compare ``record`` with the golden file (or rewrite it when asked to)."""
    text = json.dumps(record, indent=1, sort_keys=True) + "\n"
    if regen:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    if not path.is_file():
        pytest.fail(f"{path} is missing: run pytest tests/test_golden.py --regen-golden")
    assert record == json.loads(path.read_text()), f"differs from {path} (regenerate only on purpose)"


@pytest.mark.parametrize("model_name, target_name, case", [
    ("dodgenet", "kapoho-bay", dodgenet_case), ("small-conv", "wolf-mountain", small_case)])
def test_golden_outputs(model_name, target_name, case, dodgenet, regen_golden):
    target = load_target(target_name)
    model, input_shape, x = case(dodgenet)
    qgraph = quantize(trace(model, input_shape), target).qgraph
    x = with_drain(x, len(qgraph.layers))
    placement = place(partition(qgraph, target), target)
    run = simulate_tables(load_program(build_tables(qgraph, placement, target), target), x)
    record = golden_record(run, x.shape[0])
    assert sum(record["layer_spike_counts"].values()) > 0
    check_golden(GOLDEN / model_name / target_name / "output.json", record, regen_golden)
    if model_name == "dodgenet":
        locations = np.stack([placement.chip, placement.core], axis=1)
        doc = placement_doc(placement.partitioning, target, locations)
        check_golden(GOLDEN / model_name / target_name / "placement.json",
                     doc.model_dump(mode="json"), regen_golden)
