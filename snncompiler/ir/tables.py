r"""The emitted tables: what every core of the chip holds, and how spikes find their way.

This is the compiler's final product before files are written (the artifact module writes
and loads it; the reference simulator executes it). All arrays are ``int64``.

Per core ``(chip_id, core_id)``:

* :class:`CompartmentTable`: per compartment ``k`` its layer, neuron, profile and bias;
  per profile the decays, refractory delay and threshold profile; per threshold profile
  ``vthMant``; the core's ``vmin``/``vmax``.
* :class:`SynapseTable`: synapse lists, CSR-packed. List ``L`` holds the synapses
  ``offset[ptr[L]:ptr[L+1]]`` (compartment offset from the axon's base),
  ``weight[ptr[L]:ptr[L+1]]`` (mantissa) and ``delay[ptr[L]:ptr[L+1]]`` (synaptic delay in
  steps), and has its own ``wgt_exp``, storage format, delay bits and cost in words.
* :class:`InputAxonTable`: input axon ``a`` -> ``(list[a], base[a])``.
* :class:`OutputAxonTable`: per compartment ``k`` the destinations
  ``(chip, core, axon)[ptr[k]:ptr[k+1]]``.

Delivery (the semantics the reference simulator executes; every hop costs one step):
a spike of compartment ``k`` at step ``t`` goes through each of ``k``'s output axons to
``(chip', core', axon')`` and is integrated there at ``t + 1 + D`` for a synapse of delay
``D`` (Loihi's per-compartment accumulators of future steps):

.. math:: q_{t + 1 + D}[b + o] \mathrel{+}= W \cdot 2^{6 + e_L}
          \quad \text{for each } (o, W, D) \in L, \qquad (L, b) = \text{axon}'

(``snncompiler.quant.synaptic_weight(W, e_L, weight_shift)``). Every arrival is integrated:
two spikes reaching one axon in one step add the list twice. Several source compartments may
point at the same input axon ("merged axons": sources whose synapse rows into a core are
identical, such as the inputs of one pooling window). Input neuron ``i`` (flat index of the
input shape) spiking at step ``t`` is delivered the same way through
``Tables.input_routes`` (and, for a ``(2, H, W)`` input, an event of address ``A`` of
paper Eq. 3 through ``Tables.event_map``, which is the same routes re-indexed by address).

Globally, :class:`NeuronAddresses` maps every ``(layer, neuron)`` to its
``(chip, core, compartment)``. :func:`connections_from_tables` (sparse) and
:func:`weights_from_tables` (dense) rebuild a layer's integer weights from the tables
alone, by following the routes above.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from snncompiler.ir.event_map import EventMap, address_to_neuron, neuron_to_address


#: ``core_key(chip, core) = chip * CORE_KEY_STRIDE + core``: above every core id.
CORE_KEY_STRIDE = 1 << 32


def core_key(chip: np.ndarray | int, core: np.ndarray | int) -> np.ndarray:
    """One int64 per ``(chip, core)`` pair, ordered like the pairs: ``chip 2^32 + core``."""
    return np.asarray(chip, np.int64) * CORE_KEY_STRIDE + np.asarray(core, np.int64)


#: Storage formats of a synapse list (``SynapseTable.storage``).
FORMAT_DENSE = 0
"""Every run covers one consecutive range of offsets: no per-synapse index bits."""
FORMAT_SPARSE = 1
"""Every run stores each synapse's index: ``synapse_index_bits`` more per synapse."""


@dataclass(frozen=True, eq=False)
class CompartmentTable:
    """A core's compartments and their profiles.

    Attributes
    ----------
    layer, neuron
        Per compartment: index into ``Tables.layers`` and the neuron's flat index in it.
    profile
        Per compartment: index into the ``profile_*`` arrays.
    bias_mant, bias_exp
        Per compartment bias: ``u2 = u + bias_mant * 2^bias_exp`` every step.
    profile_decay_u, profile_decay_v, profile_refract_delay
        Per compartment profile: registers ``decayU`` (the chip adds 1), ``decayV`` and
        ``refractDelay``.
    profile_threshold
        Per compartment profile: index into ``threshold_vth_mant``.
    threshold_vth_mant
        Per threshold profile: spike when ``v > vth_mant * 2^threshold_shift``.
    vmin, vmax
        The core's voltage clip range.
    """

    layer: np.ndarray
    neuron: np.ndarray
    profile: np.ndarray
    bias_mant: np.ndarray
    bias_exp: np.ndarray
    profile_decay_u: np.ndarray
    profile_decay_v: np.ndarray
    profile_refract_delay: np.ndarray
    profile_threshold: np.ndarray
    threshold_vth_mant: np.ndarray
    vmin: int
    vmax: int

    @property
    def n_compartments(self) -> int:
        return int(self.layer.size)


@dataclass(frozen=True, eq=False)
class SynapseTable:
    """A core's synapse lists, CSR-packed (see module docstring).

    Attributes
    ----------
    ptr
        ``n_lists + 1`` offsets into ``offset``/``weight``.
    offset
        Per synapse: target compartment = axon base + offset.
    weight
        Per synapse: the weight mantissa ``W`` (zero weights may be stored to keep runs dense).
    delay
        Per synapse: the synaptic delay ``D`` in steps (below ``2^delay_bits`` of its list).
    wgt_exp
        Per list: the exponent ``e``; a synapse adds ``W * 2^(6 + e)``.
    storage
        Per list: :data:`FORMAT_DENSE` or :data:`FORMAT_SPARSE`.
    delay_bits
        Per list: delay bits per synapse (0: the list uses no delays).
    words
        Per list: synapse-memory words it occupies (run-of-``synapse_run_max`` formula,
        see :func:`list_words`); a dense list's runs split at every gap in its offsets.
    """

    ptr: np.ndarray
    offset: np.ndarray
    weight: np.ndarray
    delay: np.ndarray
    wgt_exp: np.ndarray
    storage: np.ndarray
    delay_bits: np.ndarray
    words: np.ndarray

    @property
    def n_lists(self) -> int:
        return int(self.ptr.size - 1)

    def synapses(self, list_id: int) -> tuple[np.ndarray, np.ndarray]:
        """``(offset, weight)`` arrays of one list."""
        lo, hi = self.ptr[list_id], self.ptr[list_id + 1]
        return self.offset[lo:hi], self.weight[lo:hi]


@dataclass(frozen=True, eq=False)
class InputAxonTable:
    """A core's input axons: axon ``a`` delivers synapse list ``list[a]`` at ``base[a]``."""

    list: np.ndarray
    base: np.ndarray

    @property
    def n_axons(self) -> int:
        return int(self.list.size)


@dataclass(frozen=True, eq=False)
class Routes:
    """CSR destinations: source ``s`` feeds ``(chip, core, axon)[ptr[s]:ptr[s+1]]``.

    Used for a core's output axons (source = compartment) and for the input neurons
    (source = flat input index).
    """

    ptr: np.ndarray
    chip: np.ndarray
    core: np.ndarray
    axon: np.ndarray

    @property
    def n_sources(self) -> int:
        return int(self.ptr.size - 1)

    @property
    def n_entries(self) -> int:
        return int(self.chip.size)

    def targets(self, source: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        lo, hi = self.ptr[source], self.ptr[source + 1]
        return self.chip[lo:hi], self.core[lo:hi], self.axon[lo:hi]

    def sources(self) -> np.ndarray:
        """The source index of every entry (``ptr`` expanded)."""
        return np.repeat(np.arange(self.n_sources, dtype=np.int64), np.diff(self.ptr))

    def reindexed(self, order: np.ndarray) -> Routes:
        """The routes with source ``i`` feeding what source ``order[i]`` feeds here."""
        order = np.asarray(order, np.int64)
        counts = np.diff(self.ptr)[order]
        entry = expand_ranges(self.ptr[order], counts)
        ptr = np.concatenate(([0], np.cumsum(counts))).astype(np.int64)
        return Routes(ptr, self.chip[entry], self.core[entry], self.axon[entry])


#: A core's output axons: ``Routes`` indexed by the core's compartment.
OutputAxonTable = Routes


@dataclass(frozen=True, eq=False)
class CoreTables:
    """Everything one core ``(chip_id, core_id)`` holds."""

    chip_id: int
    core_id: int
    compartments: CompartmentTable
    synapses: SynapseTable
    input_axons: InputAxonTable
    output_axons: OutputAxonTable


@dataclass(frozen=True, eq=False)
class LayerInfo:
    """A layer as the tables know it: its torch names, its source and sizes."""

    name: str
    neuron_name: str
    source: str
    n_neurons: int
    n_inputs: int
    out_shape: tuple[int, ...]


@dataclass(frozen=True, eq=False)
class NeuronAddresses:
    """Where a layer's neurons live: neuron ``n`` is compartment ``compartment[n]`` of core
    ``(chip[n], core[n])``."""

    layer: str
    chip: np.ndarray
    core: np.ndarray
    compartment: np.ndarray


@dataclass(frozen=True, eq=False)
class Tables:
    """All cores' tables plus the global address tables.

    Attributes
    ----------
    target_name
        The target compiled for.
    weight_shift, threshold_shift
        From the target's registers (Loihi 1: 6 and 6).
    input_name, input_shape
        The network input population.
    layers
        Layer order; ``CompartmentTable.layer`` indexes it.
    cores
        One :class:`CoreTables` per used core, sorted by ``(chip_id, core_id)``.
    neuron_addresses
        One :class:`NeuronAddresses` per layer, in ``layers`` order.
    input_routes
        Per flat input neuron, the ``(chip, core, axon)`` its spikes enter.
    event_map
        The same routes by input address (Eq. 3), when the input is ``(2, H, W)``; else None.
    """

    target_name: str
    weight_shift: int
    threshold_shift: int
    input_name: str
    input_shape: tuple[int, ...]
    layers: tuple[LayerInfo, ...]
    cores: tuple[CoreTables, ...]
    neuron_addresses: tuple[NeuronAddresses, ...]
    input_routes: Routes
    event_map: EventMap | None

    def layer_index(self, name: str) -> int:
        for index, layer in enumerate(self.layers):
            if layer.name == name:
                return index
        raise KeyError(name)

    def layer_max_delays(self) -> list[int]:
        """Per layer (in ``layers`` order), the longest delay of a synapse into its neurons:
        axon ``a`` delivers list ``list[a]`` to compartments ``base[a] + offset``."""
        longest = np.zeros(len(self.layers), np.int64)
        for core in self.cores:
            syn, axons = core.synapses, core.input_axons
            if not syn.delay.any():
                continue
            lengths = np.diff(syn.ptr)[axons.list]
            synapse = expand_ranges(syn.ptr[axons.list], lengths)
            compartment = np.repeat(axons.base, lengths) + syn.offset[synapse]
            np.maximum.at(longest, core.compartments.layer[compartment], syn.delay[synapse])
        return longest.tolist()

    def latency_steps(self) -> int:
        """Steps from an input spike to the last output spike it can cause: the longest path
        through the layers, each hop costing :math:`1 + D_l` (one step per layer, DESIGN
        section 4, plus the layer's longest synaptic delay :math:`D_l`). It is the default
        drain of a run; without delays it is the number of layers of a chain."""
        depth: dict[str, int] = {self.input_name: 0}
        for layer, delay in zip(self.layers, self.layer_max_delays()):
            depth[layer.name] = depth[layer.source] + 1 + delay
        return max(depth.values())

    def core_index(self) -> dict[tuple[int, int], int]:
        """``(chip_id, core_id) -> position in cores``."""
        return {(c.chip_id, c.core_id): i for i, c in enumerate(self.cores)}

    def core_keys(self) -> np.ndarray:
        """:func:`core_key` of every core, in ``cores`` order (ascending)."""
        return core_key(np.array([c.chip_id for c in self.cores], np.int64),
                        np.array([c.core_id for c in self.cores], np.int64))

    def core_positions(self, chip: np.ndarray, core: np.ndarray) -> np.ndarray:
        """Positions in ``cores`` of ``(chip, core)`` pairs (vectorized; pairs must exist)."""
        return np.searchsorted(self.core_keys(), core_key(chip, core))


def event_map_of(input_shape: tuple[int, ...], routes: Routes) -> EventMap | None:
    """The input routes by address (Eq. 3) for a ``(2, H, W)`` input, else None."""
    if len(input_shape) != 3 or input_shape[0] != 2:
        return None
    _, height, width = input_shape
    by_address = routes.reindexed(address_to_neuron(np.arange(2 * height * width), height, width))
    return EventMap(height, width, by_address.ptr, by_address.chip, by_address.core, by_address.axon)


def routes_of(event_map: EventMap) -> Routes:
    """The input routes by flat input neuron: the inverse of :func:`event_map_of`."""
    routes = Routes(event_map.offsets, event_map.chip, event_map.core, event_map.axon)
    return routes.reindexed(neuron_to_address(np.arange(event_map.n_addresses), event_map.height,
                                              event_map.width))


def offsets(sizes: list[int]) -> np.ndarray:
    """CSR pointers of consecutive ranges of ``sizes``: ``[0, s_0, s_0 + s_1, ...]`` (int64)."""
    return np.concatenate([[0], np.cumsum(sizes, dtype=np.int64)]).astype(np.int64)


def expand_ranges(starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """``concatenate([arange(s, s + c) for s, c in zip(starts, counts)])``, vectorized."""
    counts = np.asarray(counts, np.int64)
    total = int(counts.sum())
    if total == 0:
        return np.zeros(0, np.int64)
    ends = np.cumsum(counts)
    first = np.repeat(np.asarray(starts, np.int64) - (ends - counts), counts)
    return first + np.arange(total, dtype=np.int64)
