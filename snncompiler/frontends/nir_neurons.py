r"""NIR neuron parameters onto our discrete CUBA neuron (see :mod:`snncompiler.frontends.nir_import`).

Continuous-time time constants become decays (forward Euler :math:`1 - dt/\tau` or exact
:math:`e^{-dt/\tau}`) snapped onto the chip's 12-bit decay grid; threshold and bias are divided
by the per-step gain :math:`g` from synapse output to voltage, which is exact because the neuron
is linear below threshold. NIR's equations give :math:`g = (1 - d_c)\,w_{in}\,(1 - d_v)\,r`;
exporters that write NIR differently from how they simulate are read by a
:class:`~snncompiler.frontends.nir_options.Flavor` (the table and the reasons are in
:mod:`snncompiler.frontends.nir_options`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import nir
import numpy as np

from snncompiler.errors import ConfigError
from snncompiler.frontends.nir_options import FLAVORS, USUAL_DT_S, Flavor
from snncompiler.ir import graph as ir
from snncompiler.target import Registers

#: Neuron-node metadata key for Loihi's refractDelay (our own extension of NIR).
REFRACTORY_KEY = "refractory_steps"


#: Decays this close to a grid point are on it: exporters write float32 (relative error 6e-8
#: in tau), far below the grid's step of 2^-12.
FLOAT32_NOISE = 1e-6


class ApproximationWarning(UserWarning):
    """A NIR parameter was moved onto the chip's grid (the message says by how much)."""


class Unsupported(Exception):
    """Raised by a converter: the node has no exact mapping; ``reason`` says why and the fix."""


@dataclass
class Context:
    """What every converter needs: the time step, the discretization and the decay grid."""

    dt_s: float
    discretization: str
    registers: Registers
    flavor: Flavor = FLAVORS["spec"]
    snapped: list[str] = field(default_factory=list)


def step_seconds(metadata: dict | None, dt_s: float | None, flavor: str) -> float:
    """The time step: the graph's ``metadata["dt"]``, ``dt_s`` or the flavor's; where none is
    given, or two disagree, a :class:`~snncompiler.errors.ConfigError` names the usual ones."""
    stored = (metadata or {}).get("dt")
    given = {"the NIR graph's metadata": None if stored is None else float(np.asarray(stored)),
             "dt_s (--dt-s)": None if dt_s is None else float(dt_s),
             f"the {flavor} exporter": FLAVORS[flavor].dt_s}
    given = {who: dt for who, dt in given.items() if dt is not None}
    if not given:
        usual = "; ".join(f"{who}: {dt:g} s" for who, dt in USUAL_DT_S.items())
        raise ConfigError("the NIR graph has no time step (metadata['dt']), and its decays depend on it",
                          [f"pass the exporter's time step with --dt-s (or `dt_s:` in the recipe's nir "
                           f"section); usual ones: {usual}", "or name the exporter with --nir-flavor"])
    (first, dt), *others = given.items()
    for who, other in others:
        if not math.isclose(dt, other, rel_tol=1e-9):
            raise ConfigError(f"{first} says dt = {dt:g} s but {who} says dt = {other:g} s",
                              ["drop dt_s to use the file's time step, or fix the file's metadata or the flavor"])
    if not (math.isfinite(dt) and dt > 0):
        raise ConfigError(f"the time step dt = {dt} s must be positive")
    return dt


def as_float_array(value) -> np.ndarray:
    return np.asarray(value, dtype=np.float64)


def uniform_value(what: str, value) -> float:
    """The single value of a per-neuron parameter array; refused when it varies."""
    arr = as_float_array(value)
    if arr.size == 0:
        raise Unsupported(f"{what} is empty")
    first = float(arr.flat[0])
    if not np.all(arr == first):
        raise Unsupported(f"{what} varies across the layer ({arr.min():.6g}..{arr.max():.6g}); a layer is "
                           "one Loihi compartment profile, so it must be equal for every neuron "
                           "(split the layer or average the parameter before export)")
    return first


def collapse(arr: np.ndarray) -> np.ndarray | float:
    """A per-neuron array that is all equal becomes a scalar."""
    arr = as_float_array(arr)
    return float(arr.flat[0]) if arr.size and np.all(arr == arr.flat[0]) else arr


def discrete_decay(tau: float, what: str, ctx: Context) -> float:
    r"""Discrete decay of a state with time constant ``tau``: :math:`1 - dt/\tau` or :math:`e^{-dt/\tau}`.

    A flavor with ``tau_times_dt`` reads ``tau`` as :math:`dt\,\tau`; :math:`\tau = \infty` is no
    decay (1).
    """
    if math.isinf(tau) and tau > 0:
        return 1.0
    if not (math.isfinite(tau) and tau > 0):
        raise Unsupported(f"{what} = {tau} must be a positive time constant")
    ratio = ctx.dt_s / (tau / ctx.dt_s if ctx.flavor.tau_times_dt else tau)
    return 1.0 - ratio if ctx.discretization == "euler" else math.exp(-ratio)


def _dt_hint(tau: float, lo: float, hi: float, ctx: Context) -> str:
    """Which of the usual exporters' time steps, or which flavor, would put the decay inside ``[lo, hi]``."""
    def fits(dt: float, flavor: Flavor) -> bool:
        return lo <= discrete_decay(tau, "", Context(dt, ctx.discretization, ctx.registers, flavor)) <= hi
    steps = [f"{dt:g} s ({who})" for who, dt in USUAL_DT_S.items() if fits(dt, ctx.flavor)]
    flavors = [name for name, flavor in FLAVORS.items()
               if flavor.tau_times_dt != ctx.flavor.tau_times_dt and fits(ctx.dt_s, flavor)]
    usual = ", ".join(f"{who} {dt:g} s" for who, dt in USUAL_DT_S.items())
    hints = ([f"it maps under dt = {' or '.join(steps)}: pass that --dt-s"] if steps else []) + \
        [f"its tau reads as dt * tau (Norse's exporter): try --nir-flavor {name}" for name in flavors]
    return "; ".join(hints) or f"no usual time step maps it ({usual})"


def snap_decay(name: str, what: str, tau: float, offset: int, rng, ctx: Context) -> float:
    r"""The decay of time constant ``tau``, moved onto the grid :math:`m / 2^b` the register ``rng`` can express.

    The register is :math:`2^b (1 - d) - \text{offset}` (the chip adds 1 to decayU); the snap
    error is at most :math:`2^{-(b+1)}`; it is reported unless within :data:`FLOAT32_NOISE`.
    Outside the register's range is refused, naming the usual time step under which it would map.
    """
    decay = discrete_decay(tau, f"tau_{what}", ctx)
    full = 1 << ctx.registers.decay_bits
    register = round(full * (1.0 - decay)) - offset
    if not rng.contains(register):
        lo, hi = (full - rng.max - offset) / full, (full - rng.min - offset) / full
        raise Unsupported(f"{what} decay {decay:.6g} (dt = {ctx.dt_s:g} s, {ctx.flavor.name} flavor) is "
                          f"outside Loihi's range [{lo:.6g}, {hi:.6g}]; {_dt_hint(tau, lo, hi, ctx)}")
    snapped = (full - register - offset) / full
    if abs(snapped - decay) > FLOAT32_NOISE:
        ctx.snapped.append(f"{name}: {what} decay {decay:.9g} -> {snapped:.9g} "
                           f"(error {abs(snapped - decay):.3g})")
    return snapped


def refractory_steps(node: nir.NIRNode, default: int) -> int:
    """The node's ``metadata["refractory_steps"]``, else the flavor's ``default``."""
    value = (node.metadata or {}).get(REFRACTORY_KEY, default)
    steps = float(np.asarray(value))
    if steps != round(steps) or steps < 1:
        raise Unsupported(f"metadata {REFRACTORY_KEY}={value} must be a positive integer")
    return int(steps)


def neuron_node(name: str, node: nir.NIRNode, ctx: Context, *, tau_syn, tau_mem, w_in) -> ir.CubaLIF:
    """Shared mapping of CubaLIF / LIF / IF (``tau_syn`` / ``tau_mem`` None: that state is absent)."""
    regs, flavor = ctx.registers, ctx.flavor
    if np.any(as_float_array(node.v_reset) != 0):
        raise Unsupported("v_reset must be 0: Loihi resets the voltage to 0 after a spike")
    r = uniform_value("r", node.r)
    theta = uniform_value("v_threshold", node.v_threshold)
    if tau_syn is None:
        current_decay, syn_gain = 0.0, 1.0
    else:
        tau = uniform_value("tau_syn", tau_syn)
        current_decay = snap_decay(name, "current", tau, 1, regs.decay_u, ctx)
        syn_gain = 1.0 - discrete_decay(tau, "tau_syn", ctx) if flavor.current_gain else 1.0
    if tau_mem is None:  # IF: v += dt r I, no leak
        voltage_decay, mem_gain, v_leak = 1.0, ctx.dt_s if flavor.voltage_gain else 1.0, 0.0
    else:
        tau = uniform_value("tau_mem", tau_mem)
        voltage_decay = snap_decay(name, "voltage", tau, 0, regs.decay_v, ctx)
        mem_gain = 1.0 - discrete_decay(tau, "tau_mem", ctx) if flavor.voltage_gain else 1.0
        v_leak = as_float_array(node.v_leak)
    gain = syn_gain * (uniform_value("w_in", w_in) if flavor.w_in_gain else 1.0) * mem_gain * r
    if not (math.isfinite(gain) and gain > 0):
        raise Unsupported(f"the input gain g = {gain:.6g} ({flavor.name} flavor) must be positive and finite")
    bias = collapse(mem_gain * v_leak / gain)
    default = flavor.refractory_cuba if tau_syn is not None else flavor.refractory_lif
    return ir.CubaLIF(current_decay=current_decay, voltage_decay=voltage_decay,
                      threshold=theta / gain, bias=bias, refractory_steps=refractory_steps(node, default))
