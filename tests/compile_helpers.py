"""Helpers for the partition, place and tables tests: tiny targets, random networks, oracles."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from synthetic_nets import ConvSpec, DenseSpec, PoolSpec, build_qgraph
from snncompiler.target import TARGETS_DIR, load_target

#: Small core limits so that tiny networks split a lot (others copied from loihi1.yaml).
TINY_CORES = {
    "small": dict(compartments=48, input_axons=160, output_axons=128, synapse_memory_words=400,
                  compartment_profiles_max=3, threshold_profiles_max=2, axon_compartment_base_max=15),
    "narrow": dict(compartments=32, input_axons=200, output_axons=64, synapse_memory_words=300,
                   compartment_profiles_max=31, threshold_profiles_max=7, axon_compartment_base_max=7),
}


def tiny_target(tmp_path: Path, name: str, n_chips: int = 8, cores_per_chip: int = 6):
    """A board of ``n_chips`` chips of ``cores_per_chip`` cores with :data:`TINY_CORES` limits."""
    chip = yaml.safe_load((TARGETS_DIR / "loihi1.yaml").read_text())
    chip["name"] = f"tiny-{name}"
    chip["core"].update(TINY_CORES[name])
    chip["cores_per_chip"], chip["cores_per_tile"], chip["tile_grid"] = cores_per_chip, cores_per_chip, [1, 1]
    (tmp_path / f"chip-{name}.yaml").write_text(yaml.safe_dump(chip))
    board = {"name": f"tiny-{name}-board", "chip": f"chip-{name}.yaml", "n_chips": n_chips,
             "chip_grid": [n_chips, 1]}
    path = tmp_path / f"board-{name}.yaml"
    path.write_text(yaml.safe_dump(board))
    return load_target(path)


def random_qgraph(seed: int):
    """A random chain of 2-4 layers (conv with stride/padding, pools, dense) on a small input."""
    rng = np.random.default_rng(seed)
    h, w = int(rng.integers(8, 17)), int(rng.integers(8, 17))
    shape, specs = (2, h, w), []
    for _ in range(int(rng.integers(2, 5))):
        choice = rng.integers(0, 3) if len(shape) == 3 else 2
        if choice == 2 and int(np.prod(shape)) > 150:
            choice = 0 if min(shape[1:]) >= 4 else 1
        if choice == 0 and min(shape[1:]) >= 4:
            specs.append(PoolSpec(2))
            shape = (shape[0], shape[1] // 2, shape[2] // 2)
        elif choice in (0, 1):
            k, s, p = int(rng.choice([1, 3])), int(rng.choice([1, 2])), int(rng.integers(0, 2))
            if min(shape[1:]) + 2 * p < k:
                continue
            spec = ConvSpec(int(rng.integers(1, 9)), k, s, p)
            specs.append(spec)
            shape = (spec.out_channels, (shape[1] + 2 * p - k) // s + 1, (shape[2] + 2 * p - k) // s + 1)
        else:
            specs.append(DenseSpec(int(rng.integers(3, 40))))
            shape = (specs[-1].out_features,)
    density = float(rng.choice([1.0, 0.6, 0.3]))
    return build_qgraph((2, h, w), specs, seed=seed, density=density)


def run_words_oracle(offsets: np.ndarray, sparse: bool, target) -> int:
    """Words of one list, by walking it: a dense list's runs end at every gap or after
    ``synapse_run_max`` synapses; a sparse list's runs after ``synapse_run_max``."""
    core, regs = target.chip.core, target.chip.registers
    bits = regs.weight_bits + core.synapse_tag_bits + (core.synapse_index_bits if sparse else 0)
    words, run = 0, 0
    for i in range(len(offsets)):
        starts_new = run == core.synapse_run_max or (not sparse and i > 0 and offsets[i] != offsets[i - 1] + 1)
        if i > 0 and starts_new:
            words += -(-(run * bits + core.synapse_run_header_bits) // core.synapse_word_bits)
            run = 0
        run += 1
    if run:
        words += -(-(run * bits + core.synapse_run_header_bits) // core.synapse_word_bits)
    return words
