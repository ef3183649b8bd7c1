r"""Write a :class:`~snncompiler.ir.qgraph.QuantizedGraph` in the HDF5 layout lava-dl's netx reads.

The layout (lava-dl ``netx/README.md`` and the reader ``netx/hdf5.py`` with ``NetDict`` in
``netx/utils.py``)::

    layer/0          type='input', shape=(C, H, W)
    layer/<i>        type='conv'  shape=(C, H, W), weight (out, in/groups, kh, kw), stride (2,),
                     padding (2,), dilation (2,), groups, inChannels, outChannels, kernelSize (2,)
                     type='flatten' shape=(N,)      (before a dense layer fed by a conv layer)
                     type='dense' shape=(N,), weight (out, in), inFeatures, outFeatures
                     bias (optional; conv: (W, H, C) order, dense: (N,))
    layer/<i>/neuron type='CUBA', iDecay, vDecay, vThMant, refDelay, wgtExp, gradedSpike

``type`` is a one-element fixed-length byte string array (as lava-dl's slayer writes it and
``NetDict`` reads it), ``shape`` is channels first (netx reverses it to its (x, y, z) order),
conv weights are in torch layout (netx flips and transposes them itself).

Units follow netx: its LIF gets ``du = iDecay - 1`` and ``dv = vDecay`` and Lava's fixed-point
LIF multiplies the current by ``4096 - (du + 1)``, so ``iDecay = decayU + 1`` (the decay the
chip applies) and ``vDecay = decayV``. A ``weight`` is what one spike adds in units of
:math:`2^6` (netx re-derives its own weight exponent from it), so the file holds the chip's
effective weights :math:`W 2^{e}` (:math:`\lfloor W 2^{e} \rfloor` for :math:`e < 0`, as the chip
floors); ``wgtExp`` records our exponent. netx fixes ``bias_exp = 6``, so ``bias`` is
:math:`\text{biasMant}\, 2^{\text{biasExp} - 6}`. Also written, ignored by netx: ``name``,
``neuronName`` and ``op`` (the torch layer names and operation).

Pooling: netx cannot load ``pool`` layers (its reader raises NotImplementedError). Here every
pooling layer is itself a spiking layer (its own compartments), so folding it into the next
conv would remove a layer of neurons and change the network. Instead each pooling layer is
written as what the quantized graph already makes of it: a ``conv`` layer with
``groups = channels`` and the pool's uniform integer weights, which netx loads and which
computes exactly the same thing. ``op`` says it was a pool.

What netx cannot run exactly is refused with an :class:`~snncompiler.errors.ExportError`
naming every layer: effective weights outside the 8-bit mixed-sign range netx's
``optimize_weight_bits`` accepts (it would clip them); biases that are not whole multiples of
:math:`2^6` (quantize with ``bias_exponent = 6``, ``--bias-exponent 6``, and every bias is one);
and a refractory period other than 1 step: ``refDelay`` is written but netx's CUBA neuron has no
refractory period and ignores it (lava-dl's own netx-to-NIR bridge says "refdelay not
supported, setting to 1"), so Lava would let the neuron integrate during the steps Loihi holds
it at 0. There is no equivalent network without a refractory period, so it is refused.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from snncompiler.errors import ExportError
from snncompiler.ir.qgraph import QuantizedGraph, QuantizedLayer
from snncompiler.quant import synaptic_weight
from snncompiler.safe_files import write_file_atomically

#: netx/hdf5.py: ``'bias_exp': 6`` for CUBA neurons.
NETX_BIAS_EXP = 6
#: netx/utils.py optimize_weight_bits clips mixed-sign weights to [-256, 254].
NETX_WEIGHT_RANGE = (-256, 254)
#: The only refractory period netx's CUBA neuron runs (it ignores refDelay).
NETX_REFRACT_DELAY = 1
NEURON_TYPE = "CUBA"


def _type(group: h5py.Group, name: str) -> None:
    group.create_dataset("type", (1,), "S10", [name.encode("ascii")])


def _text(group: h5py.Group, key: str, value: str) -> None:
    group.create_dataset(key, data=np.bytes_(value.encode("utf8")))


def effective_weight(layer: QuantizedLayer) -> np.ndarray:
    r"""What one spike adds, in units of :math:`2^6`: :math:`W 2^e` (floored for :math:`e < 0`)."""
    return synaptic_weight(layer.weight, layer.wgt_exp, 0)


def netx_bias(layer: QuantizedLayer) -> tuple[np.ndarray | None, str | None]:
    r"""The layer's bias in netx units (:math:`2^6`), or a problem when it is not whole."""
    mant = layer.compartment.bias_for(layer.n_neurons)
    if not np.any(mant):
        return None, None
    total = mant.astype(np.int64) << layer.compartment.bias_exp
    if np.any(total % (1 << NETX_BIAS_EXP)):
        return None, (f"{layer.name}: bias biasMant * 2^{layer.compartment.bias_exp} is not a multiple "
                      f"of 2^{NETX_BIAS_EXP}, and netx fixes bias_exp = {NETX_BIAS_EXP}; quantize "
                      f"with --bias-exponent {NETX_BIAS_EXP} (recipe quantization.bias_exponent) or "
                      "drop the bias")
    return total >> NETX_BIAS_EXP, None


def _problems(qgraph: QuantizedGraph) -> list[str]:
    problems = []
    lo, hi = NETX_WEIGHT_RANGE
    for layer in qgraph.layers:
        w = effective_weight(layer)
        if w.size and (w.min() < lo or w.max() > hi):
            problems.append(f"{layer.name} ({layer.op}): effective weights W*2^wgtExp span "
                            f"{w.min()}..{w.max()}, outside netx's {lo}..{hi} (it would clip them); "
                            "quantize with wgtExp <= 0")
        problems += [p for p in [netx_bias(layer)[1]] if p]
        if layer.delay is not None:
            problems.append(f"{layer.name} ({layer.op}): synaptic delays up to {layer.max_delay} steps, "
                            "which this netx export does not write (its layers hold none); Lava would "
                            "run the network without them. Run it with snnc simulate")
        if layer.compartment.refract_delay != NETX_REFRACT_DELAY:
            problems.append(f"{layer.name} ({layer.op}): refractory period {layer.compartment.refract_delay} "
                            f"steps, but netx ignores refDelay and runs {NETX_REFRACT_DELAY}; Lava would "
                            "spike differently. Train or import the network with a refractory period of 1, "
                            "or run it with snnc simulate")
    return problems


def _write_neuron(group: h5py.Group, layer: QuantizedLayer) -> None:
    c = layer.compartment
    neuron = group.create_group("neuron")
    _text(neuron, "type", NEURON_TYPE)
    for key, value in (("iDecay", c.decay_u + 1), ("vDecay", c.decay_v), ("vThMant", c.vth_mant),
                       ("refDelay", c.refract_delay), ("wgtExp", layer.wgt_exp)):
        neuron.create_dataset(key, data=np.int64(value))
    neuron.create_dataset("gradedSpike", data=False)


def _write_layer(group: h5py.Group, layer: QuantizedLayer) -> None:
    weight = effective_weight(layer)
    shape = np.array(layer.out_shape, dtype=np.int64)
    bias, _ = netx_bias(layer)
    if layer.kind == "conv":
        _type(group, "conv")
        c_out, _, kh, kw = weight.shape
        for key, value in (("inChannels", layer.in_shape[0]), ("outChannels", c_out),
                           ("groups", layer.groups)):
            group.create_dataset(key, data=np.int64(value))
        for key, value in (("kernelSize", (kh, kw)), ("stride", layer.stride),
                           ("padding", layer.padding), ("dilation", (1, 1))):
            group.create_dataset(key, data=np.array(value, dtype=np.int64))
        if bias is not None:
            bias = bias.reshape(layer.out_shape).transpose(2, 1, 0)  # netx neurons are (W, H, C)
    else:
        _type(group, "dense")
        group.create_dataset("inFeatures", data=np.int64(weight.shape[1]))
        group.create_dataset("outFeatures", data=np.int64(weight.shape[0]))
        shape = np.array([layer.n_neurons], dtype=np.int64)
    group.create_dataset("shape", data=shape)
    group.create_dataset("weight", data=weight.astype(np.int64))
    if bias is not None:
        group.create_dataset("bias", data=bias.astype(np.int64))
    _text(group, "name", layer.name)
    _text(group, "neuronName", layer.neuron_name)
    _text(group, "op", layer.op)
    _write_neuron(group, layer)


def write_netx(qgraph: QuantizedGraph, path) -> Path:
    """Write ``qgraph`` to ``path`` in netx's HDF5 layout (module docstring); returns the path.

    Raises
    ------
    ExportError
        Every layer netx cannot load exactly, all at once (nothing is written then).
    """
    problems = _problems(qgraph)
    if problems:
        raise ExportError("the network cannot be written for lava-dl netx exactly", problems)
    shape_of = {qgraph.input_name: tuple(qgraph.input_shape)}

    def write(handle) -> None:
        with h5py.File(handle, "w") as f:
            layers = f.create_group("layer")
            index = 0
            entry = layers.create_group(str(index))
            _type(entry, "input")
            entry.create_dataset("shape", data=np.array(qgraph.input_shape, dtype=np.int64))
            for layer in qgraph.layers:
                index += 1
                if layer.kind == "dense" and len(shape_of[layer.source]) > 1:
                    flat = layers.create_group(str(index))
                    _type(flat, "flatten")
                    flat.create_dataset("shape", data=np.array([layer.n_inputs], dtype=np.int64))
                    index += 1
                _write_layer(layers.create_group(str(index)), layer)
                shape_of[layer.name] = tuple(layer.out_shape)

    return write_file_atomically(path, "the netx file", write)
