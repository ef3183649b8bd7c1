"""The quantized network in a build: ``qgraph.json`` plus one ``.npy`` per layer array.

See :class:`~snncompiler.artifact.format.LayerDoc` for the file names. Loading checks that
every array has the shape its layer implies (weights ``(co, ci / groups, kh, kw)`` or
``(out, in)``, one bias per neuron) and that each layer's source is the input or an earlier
layer, so later stages can trust it.
"""

from __future__ import annotations

import numpy as np

from snncompiler.artifact.format import CompartmentDoc, LayerDoc, QGraphDoc
from snncompiler.artifact.encoding import check_weight_step, weight_field
from snncompiler.artifact.io import DirectoryReader, DirectoryWriter
from snncompiler.errors import ArtifactError
from snncompiler.ir.qgraph import CompartmentParams, QuantizedGraph, QuantizedLayer

QGRAPH_NAME = "qgraph.json"


def _array_names(index: int) -> tuple[str, str, str]:
    return tuple(f"qgraph/layer{index:03d}_{field}.npy" for field in ("weight", "bias_mant", "delay"))


def _layer_doc(index: int, layer: QuantizedLayer) -> LayerDoc:
    params = layer.compartment
    return LayerDoc(
        index=index, name=layer.name, neuron_name=layer.neuron_name, op=layer.op,
        kind=layer.kind, source=layer.source, in_shape=tuple(map(int, layer.in_shape)),
        out_shape=tuple(map(int, layer.out_shape)),
        weight_shape=tuple(map(int, layer.weight.shape)), wgt_exp=int(layer.wgt_exp),
        scale=float(layer.scale), stride=tuple(map(int, layer.stride)),
        padding=tuple(map(int, layer.padding)), groups=int(layer.groups),
        compartment=CompartmentDoc(
            decay_u=int(params.decay_u), decay_v=int(params.decay_v),
            vth_mant=int(params.vth_mant), refract_delay=int(params.refract_delay),
            bias_exp=int(params.bias_exp), has_bias=bool(params.bias_mant.size)),
        has_delay=layer.delay is not None)


def write_qgraph(writer: DirectoryWriter, qgraph: QuantizedGraph, weight_step: int) -> None:
    """Write ``qgraph.json`` and the layers' weight fields (``W / weight_step``), bias and
    delay arrays."""
    docs = []
    for index, layer in enumerate(qgraph.layers):
        weight_name, bias_name, delay_name = _array_names(index)
        writer.write_array(weight_name, weight_field(layer.weight, weight_step))
        if layer.compartment.bias_mant.size:
            writer.write_array(bias_name, np.asarray(layer.compartment.bias_mant, np.int64).ravel())
        if layer.delay is not None:
            writer.write_array(delay_name, np.asarray(layer.delay, np.int64))
        docs.append(_layer_doc(index, layer))
    writer.write_json(QGRAPH_NAME, QGraphDoc(
        weight_step=weight_step, input_name=qgraph.input_name, input_shape=tuple(map(int, qgraph.input_shape)),
        vmin=int(qgraph.vmin), vmax=int(qgraph.vmax), layers=tuple(docs)))


def _expected_weight_shape(doc: LayerDoc) -> tuple[int, ...] | None:
    """The weight shape a layer's shapes imply (kernel sizes come from the file)."""
    if doc.kind == "dense":
        return (int(np.prod(doc.out_shape)), int(np.prod(doc.in_shape)))
    if len(doc.in_shape) != 3 or len(doc.out_shape) != 3 or len(doc.weight_shape) != 4:
        return None
    return (doc.out_shape[0], doc.in_shape[0] // doc.groups, *doc.weight_shape[2:])


def _layer_problems(doc: LayerDoc, index: int, known_sources: set[str]) -> list[str]:
    where = f"{QGRAPH_NAME} layers.{index} ({doc.name})"
    problems = []
    if doc.index != index:
        problems.append(f"{where}: index is {doc.index}, expected {index}")
    if doc.source not in known_sources:
        problems.append(f"{where}: source {doc.source!r} is neither the input nor an earlier layer")
    expected = _expected_weight_shape(doc)
    if expected != doc.weight_shape:
        problems.append(f"{where}: weight_shape {list(doc.weight_shape)} does not match its "
                        f"shapes (expected {list(expected) if expected else 'a 4-d kernel'})")
    return problems


def read_qgraph(reader: DirectoryReader, weight_step: int) -> QuantizedGraph:
    """Load the quantized network of a build for a target whose mixed-sign weight step is
    ``weight_step``, checking every shape (see module docstring)."""
    doc = reader.read_json(QGRAPH_NAME, QGraphDoc)
    check_weight_step(doc.weight_step, weight_step, f"{reader.root / QGRAPH_NAME}")
    problems: list[str] = []
    known = {doc.input_name}
    for index, layer in enumerate(doc.layers):
        problems += _layer_problems(layer, index, known)
        known.add(layer.name)
    if problems:
        raise ArtifactError(f"build {reader.root} holds an inconsistent quantized network", problems)
    layers = []
    for layer in doc.layers:
        weight_name, bias_name, delay_name = _array_names(layer.index)
        weight = reader.read_array(weight_name, len(layer.weight_shape)) * doc.weight_step
        n_neurons = int(np.prod(layer.out_shape))
        bias = (reader.read_array(bias_name, 1) if layer.compartment.has_bias
                else np.zeros(0, np.int64))
        delay = reader.read_array(delay_name, len(layer.weight_shape)) if layer.has_delay else None
        if (weight.shape != layer.weight_shape or bias.size not in (0, n_neurons)
                or (delay is not None and delay.shape != layer.weight_shape)):
            found = [weight.shape, bias.shape] + ([] if delay is None else [delay.shape])
            raise ArtifactError(f"build {reader.root}: layer {layer.name} arrays have shapes "
                                f"{', '.join(str(list(f)) for f in found)}, expected "
                                f"{list(layer.weight_shape)}, [{n_neurons}]"
                                + ("" if delay is None else f" and {list(layer.weight_shape)}"))
        params = layer.compartment
        layers.append(QuantizedLayer(
            name=layer.name, neuron_name=layer.neuron_name, op=layer.op, kind=layer.kind,
            source=layer.source, in_shape=layer.in_shape, out_shape=layer.out_shape,
            weight=weight, wgt_exp=layer.wgt_exp, scale=layer.scale, stride=layer.stride,
            padding=layer.padding, groups=layer.groups, delay=delay,
            compartment=CompartmentParams(params.decay_u, params.decay_v, params.vth_mant,
                                          params.refract_delay, bias, params.bias_exp)))
    return QuantizedGraph(input_name=doc.input_name, input_shape=doc.input_shape,
                          layers=tuple(layers), vmin=doc.vmin, vmax=doc.vmax)
