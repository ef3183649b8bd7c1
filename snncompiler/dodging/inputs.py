r"""What each scheme of the paper's comparison sees of a window (section IV-A).

A window is the last ``W`` ms of a sample (:func:`window_events`). The four schemes read it as:

* **ours** (``events``): the events binned into ``T = W`` one-millisecond steps, at most one
  spike per step, pixel and polarity (:func:`~snncompiler.dodging.dataset.window_spikes`);
* **EF** (EF-ANN, EF-SNN): the event frame :math:`F[p, y, x]` = events per pixel and polarity
  over the window (:func:`~snncompiler.events.encode.event_frame`), normalised. For
  **EF-ANN** it is standardised over its :math:`2 \times 128 \times 128` values,
  :math:`(F - \mu_F) / \sigma_F` (all zero when :math:`\sigma_F = 0`;
  :func:`standardised_frame`): the usual input scaling of a CNN, and one that the window's
  sparsity does not shrink (divided by its largest count instead, a 30 ms frame with ~0.3%
  of its pixels active, averaged by the first 4x4 pool, left the CNN at chance on a
  16-sample set it can otherwise learn by heart). For **EF-SNN** it is divided by its largest
  count, :math:`\hat F = F / \max F \in [0, 1]` (:func:`normalised_frame`), a firing rate;
* **EF-SNN** (``frame``): the chip takes spikes, not values, so :math:`\hat F` is presented at
  every one of the ``T`` steps by a deterministic rate code (an integrate-and-fire accumulator
  per pixel, started at zero):

  .. math:: S[t, p, y, x] = \lfloor (t + 1) \hat F \rfloor - \lfloor t \hat F \rfloor
            \in \{0, 1\}, \qquad t = 0 \dots T - 1,

  so the pixel with the largest count spikes at every step and a pixel with half of it at
  every second step: :math:`\sum_t S = \lfloor T \hat F \rfloor` (:func:`frame_spikes`).
  The same frame at every step, as the paper's EF-SNN, within the one-spike-per-step limit
  of an input axon;
* **EST** (EST-ANN): the window's events with their timestamps normalised to the window,
  :math:`\tau = (t - t_0) / W \in [0, 1)` (:func:`window_points`); the learnt kernel is
  in :mod:`snncompiler.dodging.baselines`.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from snncompiler.dodging.dataset import SAMPLE_MS, SampleSet, window_spikes
from snncompiler.errors import ConfigError
from snncompiler.events.encode import event_frame
from snncompiler.events.types import EventStream


def window_events(samples: SampleSet, index: int, window_ms: float,
                  sample_ms: float = SAMPLE_MS) -> EventStream:
    """The events of the last ``window_ms`` of sample ``index`` (timestamps kept)."""
    if not 0 < window_ms <= sample_ms:
        raise ConfigError(f"window {window_ms} ms must lie in (0, {sample_ms}] ms")
    stream = samples.stream(index)
    start_us = int(round((sample_ms - window_ms) * 1000))
    t = stream.events["t"]
    return stream.with_events(stream.events[np.searchsorted(t, start_us):
                                            np.searchsorted(t, int(round(sample_ms * 1000)))])


def normalised_frame(samples: SampleSet, index: int, window_ms: float) -> np.ndarray:
    """:math:`\\hat F` ``[2, H, W]`` float32 of one window (module docstring)."""
    frame = event_frame(window_events(samples, index, window_ms)).astype(np.float32)
    peak = frame.max(initial=0.0)
    return frame / peak if peak > 0 else frame


def standardised_frame(samples: SampleSet, index: int, window_ms: float) -> np.ndarray:
    """EF-ANN input ``[2, H, W]`` float32: :math:`(F - \\mu_F) / \\sigma_F` (module docstring)."""
    frame = event_frame(window_events(samples, index, window_ms)).astype(np.float64)
    std = frame.std()
    return ((frame - frame.mean()) / std if std > 0 else frame * 0).astype(np.float32)


def frame_spikes(samples: SampleSet, index: int, window_ms: float) -> np.ndarray:
    """EF-SNN input ``[T, 2, H, W]`` uint8: the rate-coded frame at every step (module
    docstring), ``T = window_ms`` one-millisecond steps."""
    n_steps = int(round(window_ms))
    # floor(t F / max F) in integers: exact, no rounding of the ratio.
    frame = event_frame(window_events(samples, index, window_ms)).astype(np.int64)
    peak = max(int(frame.max(initial=0)), 1)
    steps = np.arange(n_steps + 1, dtype=np.int64)[:, None, None, None]
    level = (steps * frame[None]) // peak
    return np.diff(level, axis=0).astype(np.uint8)


def window_points(samples: SampleSet, index: int, window_ms: float) -> np.ndarray:
    """EST input: ``[n, 4]`` float32 rows ``(x, y, tau, p)`` of the window's events."""
    stream = window_events(samples, index, window_ms)
    ev = stream.events
    start_us = (SAMPLE_MS - window_ms) * 1000.0
    tau = (ev["t"] - start_us) / (window_ms * 1000.0)
    return np.stack([ev["x"], ev["y"], tau, ev["p"]], axis=1).astype(np.float32)


#: The spiking schemes' input encodings, by name (``TrainConfig.input``).
SPIKE_ENCODINGS: dict[str, Callable[[SampleSet, int, float], np.ndarray]] = {
    "events": window_spikes, "frame": frame_spikes}


def spike_encoding(name: str) -> Callable[[SampleSet, int, float], np.ndarray]:
    """The spike encoding called ``name`` (:data:`SPIKE_ENCODINGS`)."""
    if name not in SPIKE_ENCODINGS:
        raise ConfigError(f"unknown input encoding {name!r}",
                          [f"the encodings are: {', '.join(SPIKE_ENCODINGS)}"])
    return SPIKE_ENCODINGS[name]
