"""One time step of Loihi 1 compartments, vectorized: the arithmetic both simulators share.

DESIGN section 3, per compartment, in this order::

    u   = wrap( RTZ(u * (4096 - (decayU + 1))) + q, current_bits )
    u2  = wrap( u + biasMant * 2^biasExp, current_bits )
    v   = clip( RTZ(v * (4096 - decayV)) + u2, vmin, vmax )
    if refractory counter > 0: v = 0
    spike = v > vthMant * 2^6
    on spike: v = 0 (u kept), counter = refractDelay;  then counter = max(counter - 1, 0)

``q`` is the synaptic input of this step, already wrapped to ``input_bits``.
Parameters may be scalars or per-compartment arrays, so one call can advance compartments of
several layers (as a core holding pieces of different layers does).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from snncompiler.quant import (bias_value, clip_voltage, current_multiplier, rtz_decay,
                               threshold_value, voltage_multiplier, wrap_signed)
from snncompiler.ir.qgraph import CompartmentParams
from snncompiler.target import Registers


@dataclass(frozen=True, eq=False)
class CompartmentConstants:
    """Per-compartment constants in the form the step needs (int64 arrays or scalars)."""

    mult_u: np.ndarray
    mult_v: np.ndarray
    bias: np.ndarray
    threshold: np.ndarray
    refract_delay: np.ndarray
    vmin: int
    vmax: int
    decay_bits: int
    current_bits: int

    @classmethod
    def from_params(cls, params: CompartmentParams, n_compartments: int, regs: Registers,
                    vmin: int, vmax: int) -> CompartmentConstants:
        """Constants of one layer's compartments from its quantized parameters."""
        return cls(mult_u=np.int64(current_multiplier(params.decay_u, regs.decay_bits)),
                   mult_v=np.int64(voltage_multiplier(params.decay_v, regs.decay_bits)),
                   bias=bias_value(params.bias_for(n_compartments), params.bias_exp),
                   threshold=np.int64(threshold_value(params.vth_mant, regs.threshold_shift)),
                   refract_delay=np.int64(params.refract_delay), vmin=vmin, vmax=vmax,
                   decay_bits=regs.decay_bits, current_bits=regs.current_bits)


def compartment_step(u: np.ndarray, v: np.ndarray, refractory: np.ndarray, q: np.ndarray,
                     c: CompartmentConstants) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Advance compartments one step; returns new ``(u, v, refractory, spiked)`` (inputs kept).

    All state arrays are int64 of one shape; ``spiked`` is boolean.
    """
    u = wrap_signed(rtz_decay(u, c.mult_u, c.decay_bits) + q, c.current_bits)
    u2 = wrap_signed(u + c.bias, c.current_bits)
    v = clip_voltage(rtz_decay(v, c.mult_v, c.decay_bits) + u2, c.vmin, c.vmax)
    v = np.where(refractory > 0, 0, v)
    spiked = v > c.threshold
    v = np.where(spiked, 0, v)
    refractory = np.maximum(np.where(spiked, c.refract_delay, refractory) - 1, 0)
    return u, v, refractory, spiked
