"""The quantize stage: :class:`~snncompiler.ir.graph.Graph` -> :class:`~snncompiler.ir.qgraph.QuantizedGraph`.

Per layer, before any partitioning (so every core holding part of a layer uses the same
scale), DESIGN section 4:

.. math::
    S = \\frac{w_{lim}}{\\max |W|}, \\qquad W_{int} = 2\\,\\mathrm{round}(W S / 2)
    \\quad \\text{(Eq. 20, } \\sigma = 2)

    \\mathrm{vthMant} = \\mathrm{round}(\\theta S 2^{e}), \\qquad
    b_{int} = b\\, S\\, 2^{6 + e} = \\mathrm{biasMant} \\cdot 2^{\\mathrm{biasExp}}
    \\ \\text{(the smallest biasExp that fits, or the one asked for)}

    \\mathrm{decayU} = 4096 (1 - d_c) - 1, \\qquad \\mathrm{decayV} = 4096 (1 - d_v)

with ``w_lim`` the largest legal even weight (254) and ``e`` the weight exponent (0 unless
asked: a negative exponent loses bits on the chip). If the threshold would overflow vthMant,
S is lowered until it fits and the report says the layer is threshold-limited.

Pooling layers become grouped convolutions with uniform weight ``w0`` (``1/k^2`` for average
pooling); their scale is ``m / w0`` with ``m`` the largest even integer <= 254 (and >= 128)
that makes ``theta S`` an integer, so the pool is represented exactly when possible.

Synaptic delays (conv and dense layers) are integers already: they are kept as they are, and
refused when off the target's range (Loihi 1: 0..62 steps); a layer whose delays are all zero
has none.

What cannot be represented (NaN/Inf weights, a decay off Loihi's range, a threshold or bias
out of range, a refractory period too long, a synaptic delay off its range) is reported for every layer at once in one
:class:`~snncompiler.errors.QuantizationError`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from pydantic import Field

from snncompiler.errors import GraphError, QuantizationError
from snncompiler.ir import graph as ir
from snncompiler.ir.qgraph import CompartmentParams, QuantizedGraph, QuantizedLayer
from snncompiler.schema import StrictOptions
from snncompiler.target import Registers, Target


class QuantizeOptions(StrictOptions):
    """Options of the quantize stage.

    ``weight_exponent``: the wgtExp every layer uses (default 0; the chip's range is checked).
    ``bias_exponent``: the biasExp every biased layer uses (None: the smallest whose mantissa
    fits, keeping the most bits; lava-dl netx fixes 6, so a netx export needs 6).
    """

    weight_exponent: int = Field(default=0, ge=-64, le=64)
    bias_exponent: int | None = Field(default=None, ge=-64, le=64)


@dataclass(frozen=True)
class LayerReport:
    """What quantizing one layer did, in float units of the trained model."""

    name: str
    op: str
    scale: float
    wgt_exp: int
    vth_mant: int
    decay_u: int
    decay_v: int
    bias_exp: int
    max_abs_weight: float
    weight_step: float
    """The float value of one integer weight step of 2: ``2 / S``."""
    worst_weight_error: float
    """``max |W - W_int / S|``: at most half a step when nothing is clipped."""
    n_weights: int
    n_clipped: int
    threshold_error: float
    bias_error: float
    decay_error: float
    limited_by: str
    """``weights`` (the usual case) or ``threshold`` (S lowered so vthMant fits)."""

    def as_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass(frozen=True)
class QuantizeResult:
    qgraph: QuantizedGraph
    report: tuple[LayerReport, ...]


def synapse_weights(syn: ir.Conv2d | ir.Linear | ir.AvgPool2d | ir.SumPool2d,
                    in_shape: tuple[int, ...]) -> tuple[str, np.ndarray, dict]:
    """A synapse node as ``(kind, float weight, conv geometry)``; pools become grouped convs."""
    if isinstance(syn, ir.Linear):
        return "dense", np.asarray(syn.weight, np.float64), {}
    if isinstance(syn, ir.Conv2d):
        geometry = {"stride": tuple(syn.stride), "padding": tuple(syn.padding), "groups": syn.groups}
        return "conv", np.asarray(syn.weight, np.float64), geometry
    channels = in_shape[0]
    kh, kw = syn.kernel
    w0 = 1.0 / (kh * kw) if isinstance(syn, ir.AvgPool2d) else 1.0
    weight = np.full((channels, 1, kh, kw), w0)
    return "conv", weight, {"stride": tuple(syn.stride), "padding": (0, 0), "groups": channels}


def _synapse_delays(syn: ir.Conv2d | ir.Linear | ir.AvgPool2d | ir.SumPool2d, w_int: np.ndarray,
                    regs: Registers, name: str, problems: list[str]) -> np.ndarray | None:
    """The node's per-synapse delays as int64, checked against the integer weights' shape and
    the target's ``synaptic_delay`` range; a zero weight's delay is stored as 0 (it means
    nothing), and None when no non-zero weight has a delay."""
    delay = getattr(syn, "delay", None)
    if delay is None:
        return None
    delay = np.asarray(delay)
    where = f"{name} ({type(syn).__name__})"
    if delay.shape != w_int.shape:
        problems.append(f"{where}: delays have shape {delay.shape}, the weights {w_int.shape}; "
                        "give one delay per weight")
        return None
    if not np.issubdtype(delay.dtype, np.integer) and not np.all(np.mod(delay, 1) == 0):
        problems.append(f"{where}: delays must be whole numbers of steps")
        return None
    delay = delay.astype(np.int64)
    rng = regs.synaptic_delay
    bad = (delay < rng.min) | (delay > rng.max)
    if bad.any():
        problems.append(f"{where}: {int(bad.sum())} delays outside {rng.min}..{rng.max} steps "
                        f"(found {int(delay.min())}..{int(delay.max())}); the chip cannot delay a synapse longer")
        return None
    delay = np.where(w_int != 0, delay, 0)
    return delay if delay.any() else None


def _exact_pool_scale(w0: float, theta_gain: float, regs: Registers,
                      s_max: float = np.inf) -> float:
    """Largest ``m / w0`` (m a multiple of the weight step, m_max/2 <= m <= m_max, and
    ``m / w0 <= s_max``) with ``theta_gain * m / w0`` integral, else ``m_max / w0``: the pool
    weight ``w0`` is then exactly ``m / S``."""
    step = regs.weight_mixed_sign.step
    m_max = regs.weight_mixed_sign.max if s_max * w0 >= regs.weight_mixed_sign.max else \
        max(step, int(s_max * w0 // step) * step)
    for m in range(m_max, m_max // 2 - 1, -step):
        level = theta_gain * m / w0
        if abs(level - round(level)) < 1e-9:
            return m / w0
    return m_max / w0


def _choose_scale(weight: np.ndarray, theta_gain: float, uniform: bool,
                  regs: Registers) -> tuple[float, str]:
    """The layer scale S and what limits it (see module docstring)."""
    w_lim = min(regs.weight_mixed_sign.max, -regs.weight_mixed_sign.min)
    max_abs = float(np.max(np.abs(weight))) if weight.size else 0.0
    s_vth = regs.vth_mant.max / theta_gain if theta_gain > 0 else np.inf
    if max_abs == 0.0:
        return min(s_vth, float(w_lim)), "weights"
    s_w = _exact_pool_scale(max_abs, theta_gain, regs) if uniform else w_lim / max_abs
    if s_w <= s_vth:
        return s_w, "weights"
    if uniform:  # the threshold limits the scale: keep the pool weight exact below it
        return _exact_pool_scale(max_abs, theta_gain, regs, s_vth), "threshold"
    return s_vth, "threshold"


def _quantize_bias(bias: np.ndarray, state_scale: float, regs: Registers, bias_exp: int | None,
                   name: str, problems: list[str]) -> tuple[np.ndarray, int, float]:
    """``b * state_scale`` as ``biasMant * 2^biasExp``: the smallest exponent that fits, or ``bias_exp``."""
    if not np.any(bias):
        return np.zeros(0, np.int64), 0, 0.0
    scaled = bias * state_scale
    peak = float(np.max(np.abs(scaled)))
    mant_max = min(regs.bias_mant.max, -regs.bias_mant.min)
    exps = range(regs.bias_exp.min, regs.bias_exp.max + 1) if bias_exp is None else [bias_exp]
    for exp in exps:
        mant = np.round(scaled / 2**exp).astype(np.int64)
        if np.max(np.abs(mant)) <= mant_max:
            error = float(np.max(np.abs(mant * 2.0**exp - scaled))) / state_scale
            return mant, exp, error
    asked = "" if bias_exp is None else f" (bias exponent {bias_exp} asked for)"
    problems.append(f"{name}: bias {peak / state_scale:.4g} needs {peak:.0f} state units, more than "
                    f"biasMant {mant_max} x 2^{exps[-1]}{asked}; lower the bias or raise the threshold")
    return np.zeros(0, np.int64), 0, 0.0


def _decay_register(factor: float, offset: int, rng, regs: Registers, what: str,
                    name: str, problems: list[str]) -> tuple[int, float]:
    """Register value for a decay factor: ``2^b (1 - factor) - offset``, range-checked."""
    full = 1 << regs.decay_bits
    if not np.isfinite(factor):
        problems.append(f"{name}: {what} decay {factor} is not a finite number")
        return rng.min, 0.0
    register = int(round(full * (1.0 - factor))) - offset
    if not rng.contains(register):
        lo = (full - rng.max - offset) / full
        hi = (full - rng.min - offset) / full
        problems.append(f"{name}: {what} decay {factor} is outside Loihi's range [{lo:.6g}, {hi:.6g}] "
                        f"(register {register} not in {rng.min}..{rng.max})")
        return rng.min, 0.0
    return register, abs(factor - (full - register - offset) / full)


def quantize_layer(layer: ir.SpikingLayer, target: Target,
                   options: QuantizeOptions, problems: list[str]) -> tuple[QuantizedLayer, LayerReport]:
    """Quantize one spiking layer; problems are appended, not raised."""
    regs = target.chip.registers
    name, neuron = layer.synapse_name, layer.neuron
    kind, weight, geometry = synapse_weights(layer.synapse, layer.in_shape)
    n_bad = int(np.count_nonzero(~np.isfinite(weight)))
    if n_bad:
        problems.append(f"{name} ({type(layer.synapse).__name__}): {n_bad} weights are NaN or Inf; "
                        "fix the training run or the checkpoint")
        weight = np.nan_to_num(weight, nan=0.0, posinf=0.0, neginf=0.0)
    exp = options.weight_exponent
    if not regs.weight_exponent.contains(exp):
        problems.append(f"weight exponent {exp} is outside {regs.weight_exponent.min}..{regs.weight_exponent.max}")
        exp = 0
    theta = float(neuron.threshold)
    if not (np.isfinite(theta) and theta > 0):
        problems.append(f"{layer.neuron_name}: threshold {theta} must be a positive finite number")
        theta = 1.0
    uniform = isinstance(layer.synapse, (ir.AvgPool2d, ir.SumPool2d))
    scale, limited_by = _choose_scale(weight, theta * 2**exp, uniform, regs)
    step, w_min, w_max = regs.weight_mixed_sign.step, regs.weight_mixed_sign.min, regs.weight_mixed_sign.max
    w_int = (step * np.round(weight * scale / step)).astype(np.int64)
    n_clipped = int(np.count_nonzero((w_int < w_min) | (w_int > w_max)))
    w_int = np.clip(w_int, w_min, w_max)
    vth_mant = int(round(theta * scale * 2**exp))
    if not regs.vth_mant.contains(vth_mant):
        problems.append(f"{layer.neuron_name}: threshold {theta} gives vthMant {vth_mant}, outside "
                        f"{regs.vth_mant.min}..{regs.vth_mant.max}; rescale the layer's weights")
    decay_u, err_u = _decay_register(neuron.current_decay, 1, regs.decay_u, regs, "current",
                                     layer.neuron_name, problems)
    decay_v, err_v = _decay_register(neuron.voltage_decay, 0, regs.decay_v, regs, "voltage",
                                     layer.neuron_name, problems)
    if not regs.refract_delay.contains(int(neuron.refractory_steps)):
        problems.append(f"{layer.neuron_name}: refractory period {neuron.refractory_steps} steps is "
                        f"outside {regs.refract_delay.min}..{regs.refract_delay.max}")
    state_scale = scale * 2.0 ** (regs.weight_shift + exp)
    bias = np.broadcast_to(np.asarray(neuron.bias, np.float64), layer.out_shape).ravel()
    if not np.all(np.isfinite(bias)):
        problems.append(f"{layer.neuron_name}: bias has NaN or Inf values")
        bias = np.nan_to_num(bias)
    bias_mant, bias_exp, bias_error = _quantize_bias(bias, state_scale, regs, options.bias_exponent,
                                                     layer.neuron_name, problems)
    compartment = CompartmentParams(decay_u, decay_v, vth_mant, int(neuron.refractory_steps),
                                    bias_mant, bias_exp)
    delay = _synapse_delays(layer.synapse, w_int, regs, name, problems)
    qlayer = QuantizedLayer(name=name, neuron_name=layer.neuron_name, op=type(layer.synapse).__name__,
                            kind=kind, source=layer.source, in_shape=layer.in_shape,
                            out_shape=layer.out_shape, weight=w_int, wgt_exp=exp,
                            compartment=compartment, scale=scale, delay=delay, **geometry)
    report = LayerReport(
        name=name, op=qlayer.op, scale=scale, wgt_exp=exp, vth_mant=vth_mant, decay_u=decay_u,
        decay_v=decay_v, bias_exp=bias_exp,
        max_abs_weight=float(np.max(np.abs(weight))) if weight.size else 0.0,
        weight_step=step / scale,
        worst_weight_error=float(np.max(np.abs(weight - w_int / scale))) if weight.size else 0.0,
        n_weights=int(weight.size), n_clipped=n_clipped,
        threshold_error=abs(theta - vth_mant / (scale * 2**exp)), bias_error=bias_error,
        decay_error=max(err_u, err_v), limited_by=limited_by)
    return qlayer, report


def quantize(graph: ir.Graph, target: Target, options: QuantizeOptions | None = None) -> QuantizeResult:
    """Quantize every spiking layer of ``graph`` for ``target`` (see module docstring)."""
    options = options or QuantizeOptions()
    layers = graph.spiking_layers()
    if not layers:
        raise GraphError("the model has no spiking layer (an empty Sequential?): there is nothing "
                         "to put on the chip", ["give a network with at least one synapse layer "
                                                "followed by a spiking neuron"])
    # A layer's source is named by its neuron in the IR; in the quantized graph by its layer name.
    layer_of_neuron = {layer.neuron_name: layer.synapse_name for layer in layers}
    problems: list[str] = []
    bias_range = target.chip.registers.bias_exp
    if options.bias_exponent is not None and not bias_range.contains(options.bias_exponent):
        problems.append(f"bias exponent {options.bias_exponent} is outside {bias_range.min}..{bias_range.max}")
        options = replace(options, bias_exponent=None)
    qlayers, reports = [], []
    for layer in layers:
        qlayer, report = quantize_layer(layer, target, options, problems)
        source = layer_of_neuron.get(qlayer.source, qlayer.source)
        qlayers.append(replace(qlayer, source=source))
        reports.append(report)
    if problems:
        raise QuantizationError("the model cannot be represented in Loihi's integer registers", problems)
    input_name = next(n for n, node in graph.nodes.items() if isinstance(node, ir.Input))
    voltage = target.chip.registers.voltage
    qgraph = QuantizedGraph(input_name=input_name, input_shape=tuple(graph.nodes[input_name].shape),
                            layers=tuple(qlayers), vmin=voltage.min, vmax=voltage.max)
    return QuantizeResult(qgraph=qgraph, report=tuple(reports))
