"""Hardware targets: strict pydantic models loaded from ``targets/*.yaml``.

A board file names its chip file (``chip: loihi1.yaml``, resolved beside it) and says how many
chips it has and how they are laid out. Every hardware number the compiler uses comes from
these models; code asks the target and never writes a limit as a literal.

Loading is strict: an unknown key, a missing key, a wrong type or an impossible value (a range
whose min exceeds its max, a zero core count) is a :class:`~snncompiler.errors.TargetError`
naming the file and the key.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, model_validator

from snncompiler.errors import TargetError
from snncompiler.schema import read_yaml_mapping, validate_model
from snncompiler.shipped import shipped_dir

#: Folder of the targets shipped with the project (the repository's ``targets/``).
TARGETS_DIR = shipped_dir("targets")


#: Largest energy (pJ), time (ns) or measured figure a target may give: far above any real
#: Loihi figure, it only keeps absurd values (1e308) out of the estimates' arithmetic.
MAX_FIGURE = 1e9

#: Per register range, the widest bounds a Loihi-1-like chip may declare (the schema's sanity
#: limits, not hardware numbers: the shipped values live in targets/loihi1.yaml).
REGISTER_BOUNDS = {"weight_mixed_sign": (-(1 << 16), 1 << 16), "weight_excitatory": (0, 1 << 16),
                   "weight_exponent": (-16, 16), "vth_mant": (1, 1 << 24),
                   "bias_mant": (-(1 << 20), 1 << 20), "bias_exp": (0, 16),
                   "decay_u": (0, 1 << 16), "decay_v": (0, 1 << 16), "refract_delay": (1, 1 << 10),
                   "synaptic_delay": (0, 1 << 10), "voltage": (-(1 << 31), 1 << 31)}

#: A mesh layout: [east-west, north-south].
Grid = Annotated[list[Annotated[int, Field(gt=0, le=1 << 12)]], Field(min_length=2, max_length=2)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


class IntRange(_Strict):
    """An inclusive integer range ``min..max`` with an optional step (legal values are
    ``min + k * step``)."""

    min: int
    max: int
    step: int = Field(default=1, gt=0)

    @model_validator(mode="after")
    def _ordered(self) -> IntRange:
        if self.min > self.max:
            raise ValueError(f"min ({self.min}) is greater than max ({self.max})")
        return self

    def contains(self, value: int) -> bool:
        """Whether ``value`` is a legal member of the range."""
        return self.min <= value <= self.max and (value - self.min) % self.step == 0


class CoreLimits(_Strict):
    """What one neuro-core holds (Loihi 1: DESIGN section 3)."""

    compartments: int = Field(gt=0, le=1 << 14)
    input_axons: int = Field(gt=0, le=1 << 16)
    output_axons: int = Field(gt=0, le=1 << 16)
    synapse_memory_words: int = Field(gt=0, le=1 << 20)
    synapse_word_bits: int = Field(gt=0, le=512)
    synapse_run_max: int = Field(gt=0, le=1 << 12)
    synapse_run_header_bits: int = Field(ge=0, le=64)
    synapse_index_bits: int = Field(ge=0, le=32)
    synapse_delay_bits_max: int = Field(ge=0, le=16)
    synapse_tag_bits: int = Field(ge=0, le=16)
    compartment_profiles_max: int = Field(gt=0, le=1 << 10)
    threshold_profiles_max: int = Field(gt=0, le=1 << 10)
    axon_compartment_base_max: int = Field(ge=0, le=1 << 16)


class Registers(_Strict):
    """Register widths and legal ranges of a compartment and its synapses."""

    weight_bits: int = Field(gt=0, le=16)
    weight_mixed_sign: IntRange
    weight_excitatory: IntRange
    weight_exponent: IntRange
    weight_shift: int = Field(ge=0, le=24)
    threshold_shift: int = Field(ge=0, le=24)
    vth_mant: IntRange
    bias_mant: IntRange
    bias_exp: IntRange
    decay_bits: int = Field(gt=0, le=24)
    decay_u: IntRange
    decay_v: IntRange
    refract_delay: IntRange
    synaptic_delay: IntRange
    input_bits: int = Field(gt=0, le=62)
    current_bits: int = Field(gt=0, le=62)
    voltage: IntRange

    @model_validator(mode="after")
    def _within_bounds(self) -> Registers:
        problems = [f"{name} {getattr(self, name).min}..{getattr(self, name).max} is not within "
                    f"{lo}..{hi}" for name, (lo, hi) in REGISTER_BOUNDS.items()
                    if not lo <= getattr(self, name).min <= getattr(self, name).max <= hi]
        if not self.voltage.min < 0 < self.voltage.max:
            problems.append(f"voltage {self.voltage.min}..{self.voltage.max} must hold 0 strictly inside")
        if problems:
            raise ValueError("; ".join(problems))
        return self


class EnergyFigures(_Strict):
    """Per-operation energies in picojoules (Davies et al. 2018, pre-silicon)."""

    synaptic_op_pj: float = Field(gt=0, le=MAX_FIGURE)
    neuron_update_inactive_pj: float = Field(gt=0, le=MAX_FIGURE)
    neuron_update_active_pj: float = Field(gt=0, le=MAX_FIGURE)
    spike_within_tile_pj: float = Field(gt=0, le=MAX_FIGURE)
    hop_east_west_pj: float = Field(gt=0, le=MAX_FIGURE)
    hop_north_south_pj: float = Field(gt=0, le=MAX_FIGURE)


class FloatRange(_Strict):
    """An inclusive range ``min..max`` of a measured or estimated figure."""

    min: float = Field(gt=0, le=MAX_FIGURE)
    max: float = Field(gt=0, le=MAX_FIGURE)

    @model_validator(mode="after")
    def _ordered(self) -> FloatRange:
        if self.min > self.max:
            raise ValueError(f"min ({self.min}) is greater than max ({self.max})")
        return self


class TimingFigures(_Strict):
    """Per-operation times in nanoseconds (Davies et al. 2018, Table 1) for latency estimates.

    ``barrier_sync_ns`` is the time-step barrier synchronization, given as a range (min..max).
    """

    synaptic_op_ns: float = Field(gt=0, le=MAX_FIGURE)
    neuron_update_active_ns: float = Field(gt=0, le=MAX_FIGURE)
    neuron_update_inactive_ns: float = Field(gt=0, le=MAX_FIGURE)
    spike_within_tile_ns: float = Field(gt=0, le=MAX_FIGURE)
    hop_east_west_ns: float = Field(gt=0, le=MAX_FIGURE)
    hop_north_south_ns: float = Field(gt=0, le=MAX_FIGURE)
    barrier_sync_ns: FloatRange


class Chip(_Strict):
    """One chip: its core count, mesh layout, core limits, registers, energies and times."""

    name: str
    cores_per_chip: int = Field(gt=0, le=1 << 12)
    embedded_x86_cores: int = Field(gt=0, le=64)
    cores_per_tile: int = Field(gt=0, le=64)
    tile_grid: Grid
    core: CoreLimits
    registers: Registers
    energy: EnergyFigures
    timing: TimingFigures

    @model_validator(mode="after")
    def _tiles_hold_cores(self) -> Chip:
        tiles = self.tile_grid[0] * self.tile_grid[1]
        if tiles * self.cores_per_tile != self.cores_per_chip:
            raise ValueError(
                f"tile_grid {list(self.tile_grid)} x cores_per_tile {self.cores_per_tile} "
                f"= {tiles * self.cores_per_tile} cores, but cores_per_chip is {self.cores_per_chip}")
        return self


class MeasuredFigures(_Strict):
    """Figures measured on real hardware, shown next to estimates for context."""

    idle_power_mw: float = Field(gt=0, le=MAX_FIGURE)
    dynamic_power_mw: float = Field(gt=0, le=MAX_FIGURE)
    inferences_per_s: float = Field(gt=0, le=MAX_FIGURE)
    energy_per_inference_mj: float = Field(gt=0, le=MAX_FIGURE)


class Target(_Strict):
    """A board: ``n_chips`` chips laid out as ``chip_grid`` (east-west x north-south)."""

    name: str
    chip: Chip
    n_chips: int = Field(gt=0, le=1 << 12)
    chip_grid: Grid
    measured: MeasuredFigures | None = None

    @model_validator(mode="after")
    def _grid_holds_chips(self) -> Target:
        if self.chip_grid[0] * self.chip_grid[1] != self.n_chips:
            raise ValueError(f"chip_grid {list(self.chip_grid)} does not hold n_chips = {self.n_chips}")
        return self

    @property
    def n_cores(self) -> int:
        """Neuro-cores on the whole board."""
        return self.n_chips * self.chip.cores_per_chip

    @property
    def n_compartments(self) -> int:
        """Compartments on the whole board."""
        return self.n_cores * self.chip.core.compartments

    def chips_needed(self, n_cores: int) -> int:
        """Chips a placement of ``n_cores`` cores needs at the least."""
        return math.ceil(n_cores / self.chip.cores_per_chip)


def _read_yaml(path: Path) -> dict[str, Any]:
    return read_yaml_mapping(path, TargetError, "target file")


def _validate(model: type[BaseModel], data: dict[str, Any], path: Path) -> Any:
    return validate_model(model, data, TargetError, f"invalid target file {path}",
                          "check its spelling against targets/loihi1.yaml")


def resolve_target_path(name_or_path: str | Path) -> Path:
    """The YAML file for a target given by name (``kapoho-bay``) or by path."""
    candidate = Path(name_or_path)
    if candidate.suffix in (".yaml", ".yml") or candidate.parent != Path("."):
        if not candidate.is_file():
            raise TargetError(f"target file {candidate} does not exist")
        return candidate
    path = TARGETS_DIR / f"{name_or_path}.yaml"
    if not path.is_file():
        raise TargetError(
            f"unknown target {name_or_path!r}",
            [f"known targets: {', '.join(list_target_names())}", "or give a path to a YAML file"])
    return path


def load_target(name_or_path: str | Path) -> Target:
    """Load and validate a board target by name or path (see module docstring)."""
    path = resolve_target_path(name_or_path)
    data = _read_yaml(path)
    if "n_chips" not in data and "cores_per_chip" in data:
        raise TargetError(f"{path} describes a chip, not a board",
                          [f"use one of the boards: {', '.join(list_target_names())}"])
    chip_ref = data.get("chip")
    if isinstance(chip_ref, str):
        chip_path = path.parent / chip_ref
        if not chip_path.is_file():
            raise TargetError(f"invalid target file {path}", [f"chip: file {chip_path} does not exist"])
        data = {**data, "chip": _validate(Chip, _read_yaml(chip_path), chip_path).model_dump()}
    return _validate(Target, data, path)


def list_target_names() -> list[str]:
    """Names of the board targets shipped in ``targets/`` (chip files excluded)."""
    names = []
    for path in sorted(TARGETS_DIR.glob("*.yaml")):
        if "n_chips" in (_read_yaml(path)):
            names.append(path.stem)
    return names
