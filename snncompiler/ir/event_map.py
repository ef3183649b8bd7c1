"""The event map: input address A (paper Eq. 3) to every (chip, core, axon) it feeds.

An event ``(x, y, p)`` of a sensor with ``H`` rows has the address

.. math:: A = 2 (x H + y) + p

and feeds the network's input neuron ``(p, y, x)`` (channels first: flat index
``p H W + y W + x``). The emit stage writes, for every address, the input-axon slots that
neuron's spikes enter on the chip; the embedded x86 cores replay them step by step.

Stored as CSR arrays: the targets of address ``A`` are ``chip[offsets[A]:offsets[A+1]]``
(and likewise ``core``, ``axon``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def input_address(x: np.ndarray, y: np.ndarray, p: np.ndarray, height: int) -> np.ndarray:
    """Paper Eq. 3: ``A = 2 (x H + y) + p`` (int64)."""
    return 2 * (np.asarray(x, np.int64) * height + np.asarray(y, np.int64)) + np.asarray(p, np.int64)


def address_to_neuron(address: np.ndarray, height: int, width: int) -> np.ndarray:
    """Flat input-neuron index ``p H W + y W + x`` of input addresses (inverse of Eq. 3)."""
    address = np.asarray(address, np.int64)
    p, xy = address % 2, address // 2
    x, y = xy // height, xy % height
    return p * height * width + y * width + x


def neuron_to_address(neuron: np.ndarray, height: int, width: int) -> np.ndarray:
    """Input address (Eq. 3) of flat input-neuron indices (inverse of :func:`address_to_neuron`)."""
    neuron = np.asarray(neuron, np.int64)
    p, yx = neuron // (height * width), neuron % (height * width)
    return input_address(yx % width, yx // width, p, height)


@dataclass(frozen=True, eq=False)
class EventMap:
    """Input address -> (chip, core, axon) targets, as CSR arrays (see module docstring)."""

    height: int
    width: int
    offsets: np.ndarray
    chip: np.ndarray
    core: np.ndarray
    axon: np.ndarray

    @property
    def n_addresses(self) -> int:
        return 2 * self.height * self.width

    def targets(self, address: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The ``(chip, core, axon)`` arrays one address feeds."""
        lo, hi = self.offsets[address], self.offsets[address + 1]
        return self.chip[lo:hi], self.core[lo:hi], self.axon[lo:hi]
