r"""How to read a NIR file: the options of the recipe's ``nir:`` section and the exporters' flavors.

Kept apart from :mod:`snncompiler.frontends.nir_import` so that a recipe (and so every compile)
can name these options without importing ``nir`` and ``h5py``; only reading a ``.nir`` file does.

NIR's equations give the per-step gain from synapse output to voltage as
:math:`g = (1 - d_c)\,w_{in}\,(1 - d_v)\,r`; exporters that write NIR differently from how
they simulate are read by a :class:`Flavor`:

=========  ==============  ==========================  ======================  ===============
flavor     dt              time constants              gain g                  refractory
=========  ==============  ==========================  ======================  ===============
spec       file / dt_s     as written                  (1-d_c) w_in (1-d_v) r  1
snntorch   1e-4 (fixed)    as written                  (1-d_c) w_in (1-d_v) r  CubaLIF 2, LIF 1
norse      file / dt_s     written tau = dt * tau      w_in (1-d_v) r          1
lava-dl    2^-12 (fixed)   as written (1 / register)   r                       1
=========  ==============  ==========================  ======================  ===============

Why: snnTorch's exporter fixes ``dt = 1e-4`` and writes ``r = tau_mem / dt``, ``w_in =
tau_syn / dt`` (gain 1, as NIR says), but its ``Synaptic`` reset to zero (with its default
``reset_delay=True``) zeroes the membrane one step after the spike, holding it at 0 for one more
step: Loihi's refractDelay 2. Its ``Leaky`` zero reset is Loihi's refractDelay 1. Its exporter
writes ``v_reset = 0`` for reset by subtraction too, which Loihi cannot do: train with
``reset_mechanism="zero"``. Norse's exporter writes ``tau = dt / tau_inv`` (that is,
``dt * tau``) and no ``w_in`` (1), while its ``LIFCell`` adds the input to the current at full
weight (``i += x``, then ``v += dt tau_mem_inv (v_leak - v + i)``). lava-dl's netx-to-NIR bridge
writes ``tau = 1 / register`` (Euler on ``dt = 2^-12``), ``w_in = tau_syn``, ``r = 1`` and the
chip's integer weights and ``vThMant``, for a chip whose current and voltage add their input at
full weight. A neuron node's ``metadata["refractory_steps"]`` (our exporter writes it) overrides
the flavor's refractory period.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Literal

from pydantic import Field

from snncompiler.schema import StrictOptions


@dataclass(frozen=True)
class Flavor:
    """How one exporter writes NIR (table in the module docstring)."""

    name: str
    dt_s: float | None
    """The exporter's fixed time step; None: it must come from the file or from ``dt_s``."""
    tau_times_dt: bool
    """The file's time constants are ``dt * tau`` (Norse)."""
    current_gain: bool
    """The current takes ``(1 - d_c)`` of its input (NIR); False: the full input (Norse, Loihi)."""
    voltage_gain: bool
    """The voltage takes ``(1 - d_v)`` of the current (NIR); False: all of it (Loihi)."""
    w_in_gain: bool = True
    """``w_in`` scales the input (NIR); False: it is the exporter's bookkeeping (lava-dl)."""
    refractory_cuba: int = 1
    refractory_lif: int = 1


FLAVORS = {flavor.name: flavor for flavor in (
    Flavor("spec", None, tau_times_dt=False, current_gain=True, voltage_gain=True),
    Flavor("snntorch", 1e-4, tau_times_dt=False, current_gain=True, voltage_gain=True, refractory_cuba=2),
    Flavor("norse", None, tau_times_dt=True, current_gain=False, voltage_gain=True),
    Flavor("lava-dl", 2.0**-12, tau_times_dt=False, current_gain=False, voltage_gain=False,
           w_in_gain=False),
)}
#: The time steps the usual exporters use, for error messages.
USUAL_DT_S = {"snnTorch (fixed in its exporter)": 1e-4, "Norse (to_nir's default)": 1e-3,
              "lava-dl (netx registers)": 2.0**-12}

#: One SNN step per millisecond of events (DESIGN section 5): the time step our exporter writes.
DEFAULT_DT_S = 1e-3
DISCRETIZATIONS = ("euler", "exp")
#: The target whose registers define the decay grid when none is given.
DEFAULT_TARGET = "kapoho-bay"


class NirOptions(StrictOptions):
    r"""Options of reading a NIR graph (:mod:`snncompiler.frontends.nir_import`), embedded as
    they are in the recipe.

    ``dt_s``: seconds per step where the file has no ``metadata["dt"]`` (None: from the file or
    the flavor, else refused). ``flavor``: the exporter's conventions, one of :data:`FLAVORS`.
    ``discretization``: ``"euler"`` (:math:`d = 1 - dt/\tau`) or ``"exp"``
    (:math:`d = e^{-dt/\tau}`).
    """

    dt_s: Annotated[float, Field(gt=0, le=1, strict=False)] | None = None
    flavor: Literal[tuple(FLAVORS)] = "spec"  # type: ignore[valid-type]
    discretization: Literal[DISCRETIZATIONS] = "euler"  # type: ignore[valid-type]
