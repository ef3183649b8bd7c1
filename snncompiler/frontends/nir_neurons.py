"""NIR neuron parameters onto our discrete CUBA neuron (see :mod:`snncompiler.frontends.nir_import`).

Continuous-time time constants become decays (forward Euler :math:`1 - dt/\\tau` or exact
:math:`e^{-dt/\\tau}`) snapped onto the chip's 12-bit decay grid; threshold and bias are divided
by the per-step gain from synapse output to voltage, :math:`g = (1 - d_c)\\,w_{in}\\,(1 - d_v)\\,r`,
which is exact because the neuron is linear below threshold.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import nir
import numpy as np

from snncompiler.ir import graph as ir
from snncompiler.target import Registers

#: Neuron-node metadata key for Loihi's refractDelay (our own extension of NIR).
REFRACTORY_KEY = "refractory_steps"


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
    snapped: list[str] = field(default_factory=list)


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
    r"""Discrete decay of a state with time constant ``tau``: :math:`1 - dt/\tau` or :math:`e^{-dt/\tau}`."""
    if not (math.isfinite(tau) and tau > 0):
        raise Unsupported(f"{what} = {tau} must be a positive finite time constant")
    ratio = ctx.dt_s / tau
    return 1.0 - ratio if ctx.discretization == "euler" else math.exp(-ratio)


def snap_decay(name: str, what: str, decay: float, offset: int, rng, ctx: Context) -> float:
    r"""Move ``decay`` onto the grid :math:`m / 2^b` the register ``rng`` can express.

    The register is :math:`2^b (1 - d) - \text{offset}` (the chip adds 1 to decayU); the snap
    error is at most :math:`2^{-(b+1)}`. Outside the register's range is refused.
    """
    full = 1 << ctx.registers.decay_bits
    register = round(full * (1.0 - decay)) - offset
    if not rng.contains(register):
        lo, hi = (full - rng.max - offset) / full, (full - rng.min - offset) / full
        raise Unsupported(f"{what} decay {decay:.6g} (dt = {ctx.dt_s:g} s) is outside Loihi's range "
                           f"[{lo:.6g}, {hi:.6g}]; check dt (pass the exporter's time step)")
    snapped = (full - register - offset) / full
    if abs(snapped - decay) > 1e-12:
        ctx.snapped.append(f"{name}: {what} decay {decay:.9g} -> {snapped:.9g} "
                           f"(error {abs(snapped - decay):.3g})")
    return snapped


def refractory_steps(node: nir.NIRNode) -> int:
    value = (node.metadata or {}).get(REFRACTORY_KEY, 1)
    steps = float(np.asarray(value))
    if steps != round(steps) or steps < 1:
        raise Unsupported(f"metadata {REFRACTORY_KEY}={value} must be a positive integer")
    return int(steps)


def neuron_node(name: str, node: nir.NIRNode, ctx: Context, *, tau_syn, tau_mem, w_in) -> ir.CubaLIF:
    """Shared mapping of CubaLIF / LIF / IF (``tau_syn`` / ``tau_mem`` None: that state is absent)."""
    regs = ctx.registers
    if np.any(as_float_array(node.v_reset) != 0):
        raise Unsupported("v_reset must be 0: Loihi resets the voltage to 0 after a spike")
    r = uniform_value("r", node.r)
    theta = uniform_value("v_threshold", node.v_threshold)
    if tau_syn is None:
        current_decay, syn_gain = 0.0, 1.0
    else:
        exact = discrete_decay(uniform_value("tau_syn", tau_syn), "tau_syn", ctx)
        current_decay, syn_gain = snap_decay(name, "current", exact, 1, regs.decay_u, ctx), 1.0 - exact
    if tau_mem is None:  # IF: v += dt r I, no leak
        voltage_decay, mem_gain, v_leak = 1.0, ctx.dt_s, 0.0
    else:
        exact = discrete_decay(uniform_value("tau_mem", tau_mem), "tau_mem", ctx)
        voltage_decay, mem_gain = snap_decay(name, "voltage", exact, 0, regs.decay_v, ctx), 1.0 - exact
        v_leak = as_float_array(node.v_leak)
    gain = syn_gain * uniform_value("w_in", w_in) * mem_gain * r
    if not (math.isfinite(gain) and gain > 0):
        raise Unsupported(f"the input gain (1-d_c) w_in (1-d_v) r = {gain:.6g} must be positive and finite")
    bias = collapse(mem_gain * v_leak / gain)
    return ir.CubaLIF(current_decay=current_decay, voltage_decay=voltage_decay,
                      threshold=theta / gain, bias=bias, refractory_steps=refractory_steps(node))
