r"""Incremental stepping of the reference simulator: one 1 ms step at a time, as events arrive.

:func:`snncompiler.sim.reference.simulate_addresses` runs a whole window that is known in
advance. A robot loop cannot wait for that: it has each step's input addresses (paper
Eq. 3) only when the step is over. A :class:`ReferenceSession` holds the compartment state
of a loaded program between calls and advances it one step per :meth:`ReferenceSession.step`
through the same kernel step (:func:`snncompiler.sim.reference_kernel.run_step`), so that

.. math:: \text{session.step}(A_0), \ldots, \text{session.step}(A_{T-1})
          \;\equiv\; \text{simulate\_addresses}(T, [(t, A_t)])

spike for spike and counter for counter (``tests/test_session.py``). As on the chip, an
address given at step ``t`` is integrated at ``t + 1``; an address repeated within one step
arrives as often as it is repeated.
"""

from __future__ import annotations

import numpy as np

from snncompiler.errors import SimulationInputError
from snncompiler.sim.reference import ReferenceProgram
from snncompiler.ir.tables import offsets
from snncompiler.sim.reference_kernel import COUNTER_NAMES, initial_state, run_step

_NO_ARRIVALS = np.zeros(0, np.int64)


class ReferenceSession:
    """A loaded program's compartment state, advanced one step per :meth:`step`.

    Parameters
    ----------
    program
        From :func:`snncompiler.sim.reference.load_program`; its tables need an event map.
    """

    def __init__(self, program: ReferenceProgram):
        if program.event_routes is None:
            raise SimulationInputError(
                f"this build's input {program.tables.input_name} "
                f"{tuple(program.tables.input_shape)} has no event map",
                ["compile a network whose input is (2, H, W) event channels"])
        self.program = program
        regs = program.target.chip.registers
        self._regs = (regs.decay_bits, regs.input_bits, regs.current_bits)
        first = offsets([layer.n_neurons for layer in program.tables.layers])
        self._output_first, self._output_end = int(first[-2]), int(first[-1])
        self._counters = np.zeros(len(COUNTER_NAMES), np.int64)
        self._core_step = np.zeros((program.n_cores, 2), np.int64)
        self.reset()

    @property
    def n_addresses(self) -> int:
        """How many input addresses the event map has (``2 H W``)."""
        return self.program.event_routes.n_sources

    @property
    def n_outputs(self) -> int:
        return self._output_end - self._output_first

    @property
    def counters(self) -> dict[str, int]:
        """The kernel's counters (steps, synaptic ops, spikes, ...) since the last reset."""
        return dict(zip(COUNTER_NAMES, self._counters.tolist()))

    @property
    def spiked_neurons(self) -> np.ndarray:
        """Flat neuron indices (the layers numbered one after the other) that spiked at the
        last step, in compartment order."""
        neuron = self.program.net.comp_neuron[self._spikes[:self._n_spikes]]
        return neuron[neuron >= 0].astype(np.int64)

    def reset(self) -> None:
        """Back to rest (every compartment at ``u = v = 0``), step 0, counters zero."""
        self._state, self._pending = initial_state(self.program.net)
        self._spikes = np.empty(self.program.n_compartments, np.int64)
        self._n_spikes = 0
        self._arrivals = (_NO_ARRIVALS, _NO_ARRIVALS, 0)
        self._messages = self._message_buffers(0)
        self._counters[:] = 0
        self.n_steps = 0

    def _message_buffers(self, n_routes: int) -> tuple[np.ndarray, np.ndarray]:
        size = n_routes + self.program.net.out_axon.size
        return np.empty(size, np.int64), np.empty(size, np.int64)

    def _take_arrivals(self, addresses) -> None:
        """Check and count this step's addresses; they are delivered at the next step."""
        address = np.asarray(addresses, np.int64).reshape(-1)
        if address.size and (address.min() < 0 or address.max() >= self.n_addresses):
            bad = address[(address < 0) | (address >= self.n_addresses)]
            raise SimulationInputError(f"step {self.n_steps}: {bad.size} input addresses outside "
                                       f"0..{self.n_addresses - 1} (first: {int(bad[0])})",
                                       ["resize the events to the network's input first"])
        source, count = np.unique(address, return_counts=True)
        ptr = self.program.event_routes.ptr
        n_routes = int((ptr[source + 1] - ptr[source]).sum())
        if n_routes + self.program.net.out_axon.size > self._messages[0].size:
            self._messages = self._message_buffers(n_routes)
        self._arrivals = (source, count.astype(np.int64), int(source.size))

    def step(self, addresses=()) -> np.ndarray:
        """Advance one step with this step's input ``addresses``; returns the output layer's
        spikes of the step, ``uint8 [n_outputs]``."""
        source, count, n_arrivals = self._arrivals
        self._take_arrivals(addresses)
        routes = self.program.event_routes
        self._core_step[:] = 0
        self._n_spikes = run_step(self.n_steps, source, count, 0, n_arrivals, routes.ptr,
                                  routes.axon, routes.messages, self.program.net, self._regs,
                                  self._state, self._pending, self._spikes, self._n_spikes,
                                  *self._messages, self._counters, self._core_step)
        self.n_steps += 1
        out = np.zeros(self.n_outputs, np.uint8)
        neuron = self.spiked_neurons
        out[neuron[neuron >= self._output_first] - self._output_first] = 1
        return out

    def drain(self, n_steps: int) -> np.ndarray:
        """``n_steps`` steps without input; returns their output spike counts, ``[n_outputs]``."""
        counts = np.zeros(self.n_outputs, np.int64)
        for _ in range(n_steps):
            counts += self.step()
        return counts
