"""Synthetic quantized networks, built by hand, for tests and benchmarks of the back end.

They stand in for a trained, quantized model where only shapes matter: random even integer
weights in the mixed-sign range, pools as grouped convolutions with uniform weights, the
paper's decays. Seeded, so a network is the same every time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from snncompiler.ir.qgraph import CompartmentParams, QuantizedGraph, QuantizedLayer

#: Paper Table 3 on Loihi's 12-bit decays: decayU = 1023, decayV = 128.
DECAY_U, DECAY_V = 1023, 128


@dataclass(frozen=True)
class ConvSpec:
    """A convolution ``in -> out_channels`` with a square kernel."""

    out_channels: int
    kernel: int
    stride: int = 1
    padding: int = 0


@dataclass(frozen=True)
class PoolSpec:
    """A pool of square kernel ``kernel`` and the same stride (a grouped conv, uniform weight)."""

    kernel: int


@dataclass(frozen=True)
class DenseSpec:
    """A fully connected layer (flattens its input)."""

    out_features: int


LayerSpec = ConvSpec | PoolSpec | DenseSpec


def _params(n: int, rng: np.random.Generator, vth_mant: int) -> CompartmentParams:
    return CompartmentParams(decay_u=DECAY_U, decay_v=DECAY_V, vth_mant=vth_mant, refract_delay=1,
                             bias_mant=rng.integers(-8, 9, n).astype(np.int64), bias_exp=0)


def _even_weights(rng: np.random.Generator, shape: tuple[int, ...], density: float) -> np.ndarray:
    w = 2 * rng.integers(-128, 128, shape)
    return (w * (rng.random(shape) < density)).astype(np.int64)


def build_qgraph(input_shape: tuple[int, ...], specs: list[LayerSpec], seed: int = 0,
                 density: float = 1.0, vmin: int = -(2**23) + 1, vmax: int = 2**23 - 1) -> QuantizedGraph:
    """A chain of quantized layers named ``L0, L1, ...`` over an input named ``input``.

    ``density`` is the fraction of conv/dense weights kept non-zero; pool weights are all
    the same even integer. Each layer gets its own threshold so profiles differ.
    """
    rng = np.random.default_rng(seed)
    shape, source, layers = tuple(input_shape), "input", []
    for index, spec in enumerate(specs):
        name = f"L{index}"
        common = dict(name=name, neuron_name=f"{name}.lif", source=source, in_shape=shape,
                      wgt_exp=0, scale=1.0)
        if isinstance(spec, DenseSpec):
            n_in = int(np.prod(shape))
            weight = _even_weights(rng, (spec.out_features, n_in), density)
            out = (spec.out_features,)
            layer = QuantizedLayer(op="Linear", kind="dense", out_shape=out, weight=weight,
                                   compartment=_params(out[0], rng, 100 + index), **common)
        elif isinstance(spec, PoolSpec):
            c, h, w = shape
            k = spec.kernel
            out = (c, h // k, w // k)
            weight = np.full((c, 1, k, k), 2 * int(rng.integers(1, 64)), dtype=np.int64)
            layer = QuantizedLayer(op="AvgPool2d", kind="conv", out_shape=out, weight=weight,
                                   compartment=_params(int(np.prod(out)), rng, 100 + index),
                                   stride=(k, k), groups=c, **common)
        else:
            c, h, w = shape
            k, s, p = spec.kernel, spec.stride, spec.padding
            out = (spec.out_channels, (h + 2 * p - k) // s + 1, (w + 2 * p - k) // s + 1)
            weight = _even_weights(rng, (spec.out_channels, c, k, k), density)
            layer = QuantizedLayer(op="Conv2d", kind="conv", out_shape=out, weight=weight,
                                   compartment=_params(int(np.prod(out)), rng, 100 + index),
                                   stride=(s, s), padding=(p, p), **common)
        layers.append(layer)
        shape, source = layer.out_shape, name
    return QuantizedGraph(input_name="input", input_shape=tuple(input_shape), layers=tuple(layers),
                          vmin=vmin, vmax=vmax)


#: DodgeNet (models/dodgenet.py, paper Table 2) as layer specs over a (2, 128, 128) input.
DODGENET_SPECS: list[LayerSpec] = [PoolSpec(4), ConvSpec(16, 3, padding=1), PoolSpec(2),
                                   ConvSpec(32, 3, padding=1), PoolSpec(2), DenseSpec(512),
                                   DenseSpec(2)]


def dodgenet_qgraph(seed: int = 0) -> QuantizedGraph:
    """DodgeNet's shapes with random even weights (33,282 neurons)."""
    return build_qgraph((2, 128, 128), DODGENET_SPECS, seed=seed)
