r"""Synaptic delays in the reference simulator: lists split by delay, axons into *rows*, and
the accumulator ring the kernel adds into.

Loihi 1 integrates a spike through a synapse of delay ``d`` (0..62) ``d`` steps after its
undelayed arrival, from one dendritic accumulator per future step. The reference simulator
does the same:

* each synapse list is split into one *sub-list* per distinct delay of its synapses (a list
  without delays is one sub-list), and each input axon of the tables into one *row* per
  sub-list of its list (``axon_split``: the rows of tables axon ``a`` are
  ``axon_split[a]:axon_split[a + 1]``), each row with its delay (``axon_delay``);
  :func:`split_by_delay`;
* every route is expanded to the rows of its axon (:func:`split_routes`), so a message
  names one row and one delay;
* the compartments' synaptic input ``q`` (and the kernel's hit bits and pending bitmap) is a
  ring of ``max delay + 1`` slots (:func:`ring_geometry`): step ``t`` works in slot
  ``t mod slots``, and a message of delay ``d`` is added in slot ``(t + d) mod slots``
  (:mod:`.reference_kernel`).

Without delays every axon is one row, the ring one slot, and nothing changes.
"""

from __future__ import annotations

import numpy as np

from snncompiler.ir.tables import expand_ranges, offsets
from snncompiler.sim.reference_kernel import BLOCK_BITS


def ring_geometry(n_compartments: int, max_delay: int) -> tuple[int, int]:
    """``(slots, stride)`` of the accumulator ring: ``max_delay + 1`` slots of ``stride``
    compartments, ``stride`` a multiple of ``64 * 2^BLOCK_BITS`` (so a slot's blocks fill whole
    words of the pending bitmap) with room for the three blocks a short run may name past the
    last compartment (:func:`.reference_kernel._short_run_blocks`)."""
    word = 64 << BLOCK_BITS
    stride = -(-(n_compartments + 3 * (1 << BLOCK_BITS)) // word) * word
    return max_delay + 1, stride


def split_by_delay(arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Lists cut into sub-lists of one delay and axons into one row per sub-list of their
    list (module docstring): the same keys, now per sub-list and row, plus ``axon_delay``
    and ``axon_split``. A list keeps its synapses' order within each delay; an empty list is
    one empty sub-list of delay 0."""
    list_ptr, delay = arrays["list_ptr"], arrays["delay"]
    n_lists = list_ptr.size - 1
    owner = np.repeat(np.arange(n_lists), np.diff(list_ptr))
    order = np.lexsort((delay, owner))  # stable: lists stay in place, each sorted by delay
    owner, delay = owner[order], delay[order]
    opens = np.ones(owner.size, bool)
    opens[1:] = (owner[1:] != owner[:-1]) | (delay[1:] != delay[:-1])
    empty = np.flatnonzero(np.diff(list_ptr) == 0)
    sub_owner = np.concatenate([owner[opens], empty])
    sub_start = np.concatenate([np.flatnonzero(opens), list_ptr[empty]])
    sub_delay = np.concatenate([delay[opens], np.zeros(empty.size, np.int64)])
    by_list = np.lexsort((sub_start, sub_owner))
    sub_start, sub_delay = sub_start[by_list], sub_delay[by_list]
    list_subs = offsets(np.bincount(sub_owner, minlength=n_lists).tolist())
    axon_list = arrays["axon_list"]
    n_rows = np.diff(list_subs)[axon_list]
    rows = expand_ranges(list_subs[axon_list], n_rows)
    return {"axon_list": rows, "axon_base": np.repeat(arrays["axon_base"], n_rows),
            "list_ptr": np.append(sub_start, list_ptr[-1]).astype(np.int64),
            "offset": arrays["offset"][order], "weight": arrays["weight"][order],
            "axon_delay": sub_delay[rows], "axon_split": offsets(n_rows.tolist())}


def split_routes(ptr: np.ndarray, axon: np.ndarray, axon_split: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """CSR routes to tables axons ``(ptr, axon)`` as routes to their rows (module docstring)."""
    ptr, axon = np.asarray(ptr, np.int64), np.asarray(axon, np.int64)
    n_rows = np.diff(axon_split)[axon]
    source = np.repeat(np.arange(ptr.size - 1), np.diff(ptr))
    per_source = np.bincount(source, weights=n_rows, minlength=ptr.size - 1).astype(np.int64)
    return offsets(per_source.tolist()), expand_ranges(axon_split[axon], n_rows)
