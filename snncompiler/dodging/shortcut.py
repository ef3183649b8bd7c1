"""The position-only shortcut check: can *where* the events are tell the label?

A data set on which the label can be read from the events' positions lets any scheme score
near 100% without using time (DESIGN section 5), so ``snnc eval`` runs this check on every set
and window. Per window and polarity ``p`` (OFF, ON) the features are the centroid
:math:`(\\bar x_p, \\bar y_p)`, the spread :math:`(\\sigma_{x,p}, \\sigma_{y,p})` and the count
:math:`\\log(1 + n_p)` -- ten numbers, nothing about *when* an event came. (A polarity without
events gets the image centre and zero spread.)

The classifier is a logistic regression
:math:`P(\\text{right} \\mid f) = \\sigma(w^\\top z + b)` on the standardised features
:math:`z = (f - \\mu) / s` (:math:`\\mu, s` of the training set), fitted on the training set
by Newton's method on the log-likelihood with an L2 penalty :math:`\\tfrac{\\lambda}{2}|w|^2`
(:math:`\\lambda = 10^{-2}`, the bias unpenalised). Its accuracy on a test set above
:data:`LEAK_LIMIT` (60%) means the set leaks position.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from snncompiler.dodging.dataset import SampleSet

#: Position-only accuracy above which a set is reported as leaking position.
LEAK_LIMIT = 0.60
FEATURE_NAMES = tuple(f"{name}_{pol}" for pol in ("off", "on")
                      for name in ("mean_x", "mean_y", "std_x", "std_y", "log_count"))


def position_features(samples: SampleSet) -> np.ndarray:
    """The ten features ``[n, 10]`` (order :data:`FEATURE_NAMES`) of every sample."""
    n = len(samples)
    sample = np.repeat(np.arange(n), samples.n_events())
    ev = samples.events
    columns = []
    for pol in (0, 1):
        mask = ev["p"] == pol
        idx = sample[mask]
        count = np.bincount(idx, minlength=n).astype(np.float64)
        safe = np.maximum(count, 1.0)
        stats = []
        for axis, centre in (("x", samples.width / 2), ("y", samples.height / 2)):
            coord = ev[axis][mask].astype(np.float64)
            mean = np.bincount(idx, coord, n) / safe
            var = np.bincount(idx, coord ** 2, n) / safe - mean ** 2
            stats.append((np.where(count > 0, mean, centre),
                          np.sqrt(np.maximum(np.where(count > 0, var, 0.0), 0.0))))
        columns += [stats[0][0], stats[1][0], stats[0][1], stats[1][1], np.log1p(count)]
    return np.stack(columns, axis=1)


@dataclass(frozen=True)
class PositionClassifier:
    """A fitted logistic regression on :func:`position_features` (module docstring)."""

    mean: np.ndarray
    scale: np.ndarray
    weights: np.ndarray
    bias: float

    def probability(self, features: np.ndarray) -> np.ndarray:
        """:math:`P(\\text{right} \\mid f)` per row of ``features``."""
        z = (features - self.mean) / self.scale
        return 1.0 / (1.0 + np.exp(-(z @ self.weights + self.bias)))

    def accuracy(self, samples: SampleSet) -> float:
        """Share of ``samples`` whose label the classifier gets right (threshold 1/2)."""
        if not len(samples):
            return 0.0
        guess = (self.probability(position_features(samples)) > 0.5).astype(np.int64)
        return float((guess == samples.labels).mean())


def fit_position_classifier(samples: SampleSet, l2: float = 1e-2,
                            n_iter: int = 50) -> PositionClassifier:
    """Fit the logistic regression on ``samples`` (Newton steps until the step is tiny)."""
    features = position_features(samples)
    mean = features.mean(0)
    scale = np.where(features.std(0) > 0, features.std(0), 1.0)
    z = np.concatenate([(features - mean) / scale, np.ones((len(features), 1))], axis=1)
    y = samples.labels.astype(np.float64)
    theta = np.zeros(z.shape[1])
    penalty = np.full(z.shape[1], l2)
    penalty[-1] = 0.0
    for _ in range(n_iter):
        prob = 1.0 / (1.0 + np.exp(-(z @ theta)))
        grad = z.T @ (prob - y) / len(y) + penalty * theta
        hess = (z.T * (prob * (1 - prob))) @ z / len(y) + np.diag(penalty) + 1e-9 * np.eye(len(theta))
        step = np.linalg.solve(hess, grad)
        theta -= step
        if np.abs(step).max() < 1e-8:
            break
    return PositionClassifier(mean, scale, theta[:-1], float(theta[-1]))
