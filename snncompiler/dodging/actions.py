"""From output spike counts to a dodge (the paper's Eq. 21).

The two output channels count the spikes of "the object comes from the left" (class 0) and
"from the right" (class 1). The channel with most spikes, count :math:`N_r`, is the approach
direction; the robot dodges the other way (an object from the left -> move right) at

.. math:: v = \\alpha \\, N_r / N_{DT}, \\qquad \\alpha = 2,

with :math:`N_{DT}` the desired true-class count of the window (Table 3:
:math:`N_{DT}/N_{DF}` = 25/5 at W = 30 ms, 30/10 at 50 ms, 70/10 at 100 ms;
:func:`desired_counts`). The speed is not
clipped: a count above :math:`N_{DT}` gives more than :math:`\\alpha`, as in Eq. 21.

**Ties and silence.** When both channels have the same count (including both zero) the
network has not told the directions apart; the robot does not move (direction ``"stay"``,
speed 0, approach ``None``). Evaluations count such a sample as a failure.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from snncompiler.errors import ConfigError, SimulationInputError
from snncompiler.sim.compare import decide

ALPHA = 2.0
#: Class index -> where the object comes from.
APPROACH = ("left", "right")
#: Class index -> where the robot moves (away from the object).
DODGE = ("right", "left")
STAY = "stay"
#: Table 3: window in ms -> (N_DT, N_DF), desired spike counts of the true and false class.
DESIRED_COUNTS = {30: (25, 5), 50: (30, 10), 100: (70, 10)}


def desired_counts(window_ms: float) -> tuple[int, int]:
    """``(N_DT, N_DF)`` of Table 3 for a window of ``window_ms``."""
    key = int(round(window_ms))
    if key != window_ms or key not in DESIRED_COUNTS:
        raise ConfigError(f"no desired spike counts for a {window_ms} ms window",
                          [f"Table 3 gives them for W = {', '.join(map(str, DESIRED_COUNTS))} ms"])
    return DESIRED_COUNTS[key]


@dataclass(frozen=True)
class DodgeAction:
    """One decoded action: approach direction (None on a tie), move direction, speed."""

    approach: str | None
    direction: str
    speed: float
    counts: tuple[int, int]

    @property
    def approach_class(self) -> int:
        """0 (left), 1 (right) or -1 (no decision)."""
        return -1 if self.approach is None else APPROACH.index(self.approach)


def _check_counts(counts: np.ndarray) -> np.ndarray:
    counts = np.asarray(counts)
    if counts.ndim < 1 or counts.shape[-1] != len(APPROACH):
        raise SimulationInputError(f"output spike counts of shape {counts.shape}: the dodging "
                                   f"network has {len(APPROACH)} output channels",
                                   ["pass the counts of the last layer, [..., 2]"])
    if (counts < 0).any():
        raise SimulationInputError("output spike counts must not be negative")
    return counts


def dodge_speed(counts: np.ndarray, n_true: float, alpha: float = ALPHA) -> np.ndarray:
    """Eq. 21 speed ``alpha * N_r / N_DT`` per sample, 0 on a tie."""
    counts = _check_counts(counts)
    speed = alpha * counts.max(axis=-1) / float(n_true)
    return np.where(decide(counts) < 0, 0.0, speed)


def decode_action(counts, n_true: float, alpha: float = ALPHA) -> DodgeAction:
    """The action for one sample's counts ``(N_left, N_right)``."""
    counts = _check_counts(np.asarray(counts).reshape(-1))
    winner = int(decide(counts))
    speed = float(dodge_speed(counts, n_true, alpha))
    pair = (int(counts[0]), int(counts[1]))
    if winner < 0:
        return DodgeAction(None, STAY, 0.0, pair)
    return DodgeAction(APPROACH[winner], DODGE[winner], speed, pair)


def window_actions(counts: np.ndarray, window_ms: float) -> list[dict] | None:
    """Eq. 21 per sample ``counts [B, 2]`` of a window, as JSON data (approach, direction,
    speed). The speed needs Table 3's :math:`N_{DT}` for the window and is None for other
    windows. None when the network does not have the dodging network's two outputs."""
    counts = np.asarray(counts)
    if counts.ndim != 2 or counts.shape[1] != len(APPROACH):
        return None
    try:
        n_true = desired_counts(window_ms)[0]
    except ConfigError:
        n_true = None
    actions = []
    for sample_counts in counts:
        action = decode_action(sample_counts, n_true or 1)
        actions.append({"approach": action.approach, "direction": action.direction,
                        "speed": None if n_true is None else action.speed})
    return actions
