r"""What stored synapses cost: the synapse-memory formulas of the hardware model.

A core's synapse memory holds each input axon's synapse list in runs of at most ``R``
synapses (``synapse_run_max``); one run of ``n`` synapses costs

.. math:: \lceil (n b + h) / w \rceil \text{ words},

with ``b`` the bits per synapse (weight + delay + tag bits, + index bits when the list is
stored sparse), ``h`` the run header bits and ``w`` the word width, all from the target.
The partition stage sizes tiles with these formulas and the checkers recompute every list's
cost with them, both after compiling and when a build is loaded.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from snncompiler.ir.tables import FORMAT_DENSE, FORMAT_SPARSE
from snncompiler.target import Target


def run_words(n_synapses: np.ndarray, bits_per_synapse: int, header_bits: int,
              word_bits: int) -> np.ndarray:
    r"""Words one run of ``n`` synapses costs: :math:`\lceil (n b + h) / w \rceil`.

    ``b = weight_bits + delay_bits + tag_bits (+ index_bits when sparse)``, ``h`` the run
    header bits, ``w`` the synapse word width. Zero synapses cost nothing (no run).
    """
    n = np.asarray(n_synapses, dtype=np.int64)
    words = -(-(n * bits_per_synapse + header_bits) // word_bits)
    return np.where(n > 0, words, 0)


def list_words(n_synapses: np.ndarray, run_max: int, bits_per_synapse: int, header_bits: int,
               word_bits: int) -> np.ndarray:
    r"""Words of a run sequence of ``n`` synapses cut into runs of at most ``run_max``.

    .. math:: \lfloor n / R \rfloor \lceil (R b + h)/w \rceil + \lceil (r b + h)/w \rceil,
              \quad r = n \bmod R
    """
    n = np.asarray(n_synapses, dtype=np.int64)
    full = run_words(np.int64(run_max), bits_per_synapse, header_bits, word_bits)
    return (n // run_max) * full + run_words(n % run_max, bits_per_synapse, header_bits, word_bits)


@dataclass(frozen=True)
class SynapseFormat:
    """Bit widths of stored synapses: the target's, with ``delay_bits`` per synapse for a
    layer's delays (:attr:`~snncompiler.ir.qgraph.QuantizedLayer.delay_bits`; 0: no delays)."""

    weight_bits: int
    delay_bits: int
    tag_bits: int
    index_bits: int
    header_bits: int
    word_bits: int
    run_max: int

    @classmethod
    def of(cls, target: Target, delay_bits: int = 0) -> SynapseFormat:
        core = target.chip.core
        return cls(target.chip.registers.weight_bits, delay_bits, core.synapse_tag_bits,
                   core.synapse_index_bits, core.synapse_run_header_bits, core.synapse_word_bits,
                   core.synapse_run_max)

    @property
    def dense_bits(self) -> int:
        return self.weight_bits + self.delay_bits + self.tag_bits

    def words(self, n: np.ndarray, storage: int) -> np.ndarray:
        """Words of ``n`` synapses in one consecutive segment (dense) or one sparse list."""
        bits = self.dense_bits + (self.index_bits if storage == FORMAT_SPARSE else 0)
        return list_words(n, self.run_max, bits, self.header_bits, self.word_bits)

    def csr_words(self, ptr: np.ndarray, offset: np.ndarray, storage: np.ndarray) -> np.ndarray:
        """Words of every list of a CSR ``(ptr, offset)`` in its ``storage`` format."""
        n_lists = ptr.size - 1
        lengths = np.diff(ptr)
        sparse = self.words(lengths, FORMAT_SPARSE)
        owner = np.repeat(np.arange(n_lists), lengths)
        starts = np.ones(offset.size, dtype=bool)
        starts[1:] = (np.diff(offset) != 1) | (owner[1:] != owner[:-1])
        seg_start = np.flatnonzero(starts)
        seg_len = np.diff(np.append(seg_start, offset.size))
        dense = np.bincount(owner[seg_start], self.words(seg_len, FORMAT_DENSE), n_lists)
        return np.where(storage == FORMAT_DENSE, dense.astype(np.int64), sparse)

    def best_storage(self, ptr: np.ndarray, offset: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The cheaper format of each list and its words (dense on ties)."""
        n = ptr.size - 1
        dense = self.csr_words(ptr, offset, np.full(n, FORMAT_DENSE))
        sparse = self.csr_words(ptr, offset, np.full(n, FORMAT_SPARSE))
        storage = np.where(sparse < dense, FORMAT_SPARSE, FORMAT_DENSE).astype(np.int64)
        return storage, np.minimum(dense, sparse)
