"""A synthetic DAVIS346 event camera: log-intensity change detection on rendered scenes.

**Pixel model (paper Eq. 1-2).** Pixel ``j`` sees the log photocurrent

.. math:: L_j(t) = \\log(E\\, R_j(t) + I_{dark}) + n_j(t)

(``E`` the illuminance in lux, ``R`` the scene reflectance, ``I_dark`` the dark current in
lux-equivalents, ``n`` the photon shot noise of standard deviation
:math:`\\sigma_{shot} / \\sqrt{E R + I_{dark}}`), and emits an event of polarity
:math:`p = \\mathrm{sign}(\\Delta L)` each time :math:`|L_j(t) - L_j(t_{last})| \\ge C_j`,
moving its reference by :math:`\\pm C_j` per event (several events per frame step when the
change spans several thresholds). Between rendered frames ``L`` is linear in time, so the
``k``-th crossing of a step from :math:`L^{-}` to :math:`L^{+}` happens at the fraction
:math:`(L_{ref} \\pm k C - L^{-}) / (L^{+} - L^{-})` of the step.

* **Threshold mismatch**: ON and OFF thresholds per pixel,
  :math:`C \\sim \\mathcal N(C_0, \\sigma_C)` clipped to ``>= C_0 / 3``.
* **Refractory period**: consecutive events of a pixel are at least ``refractory_us`` apart
  (:math:`t_k = \\max(t_k^{raw}, t_{k-1} + t_{refr})`); a crossing pushed past the end of the
  step is not emitted and its change stays pending for the next step. A step covers
  ``(t_0, t_1]``: a crossing reached exactly as the frame arrives is emitted at ``t_1``.
* **Background activity**: independent Poisson events at every pixel with rate
  :math:`r(E) = r_{leak} + r_{shot} \\sqrt{E_{ref} / E}` per pixel, uniform in time,
  ON with probability ``on_fraction``.

**Lighting (Table 1) and calibration.** Illuminance enters in three places, which is how low
light differs from normal light here: (1) the dark current compresses the log contrast of
dim scenes (reflectances 0.6 and 0.2 differ by
:math:`\\log((1200 \\cdot 0.6 + 4)/(1200 \\cdot 0.2 + 4)) = 1.09` at 1200 lux but by
:math:`\\log((15 \\cdot 0.6 + 4)/(15 \\cdot 0.2 + 4)) = 0.62` at 15 lux), so object events get
sparser; (2) shot noise jitters crossings; (3) background activity grows as
:math:`1/\\sqrt E`. The constants (:data:`SENSOR`) and the scene ranges
(:func:`~snncompiler.events.synthetic_scene.random_object`) were tuned by hand on runs of
20-30 samples per condition (then checked on 800-sample sets) until a 100 ms sample held on
average about 1765 events for a ball and 3345 for a human over the eight test sets (the
paper's averages, section III-B; reached in ``looming``: 1742 and 3416; in ``crossing``,
with balls of 3-5.6 cm radius, 800 samples per set, seed 0: 1917 and 3767) and low light
kept 45-70% of the object events with 5-7 times the noise of normal light; the figures per
set are in models/dodgenet_training.md.

Rendering goes one frame step (``frame_us`` = 2 ms; crossing times are interpolated inside
it) at a time and touches only the pixels the object covers in that frame or the one before;
every other pixel sees a static scene and emits only background activity (which, unlike
object events, is not subject to the refractory period). A 100 ms sample takes about 20-40
ms for a ball and 60-120 ms for a human on a shared 2-core machine.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from snncompiler.errors import ConfigError
from snncompiler.events.prepare import PAPER_SIZE, resize_events
from snncompiler.events.synthetic_crossing import (CROSSING, Shake, crossing_scene,
                                                   flicker_events, hot_pixel_events)
from snncompiler.events.synthetic_scene import (DAVIS346_SIZE, OBJECTS, make_background,
                                                random_object, union_box)

#: The scenes: ``crossing`` (default; the label is the direction of lateral motion,
#: :mod:`~snncompiler.events.synthetic_crossing`) and ``looming`` (the object keeps its
#: bearing, so its side of the image is the label; no flicker, hot pixels, shake or distractor).
SCENARIOS = ("crossing", "looming")
from snncompiler.events.types import EventStream, make_events


@dataclass(frozen=True)
class Lighting:
    """One lighting condition of Table 1: a place and its illuminance."""

    name: str
    place: str  # "indoor" or "outdoor"
    lux: float
    flicker_rate_hz: float = 0.0  # lamp-flicker events per pixel and second (crossing only)

    @property
    def outdoor(self) -> bool:
        return self.place == "outdoor"


#: Table 1: indoor 1200 / 15 lux, outdoor 10000 / 25 lux. Indoor lamps flicker at 100 Hz,
#: most visibly in a dim room (``flicker_rate_hz``: about 60 and 230 events per 100 ms over
#: the DAVIS346 array); daylight does not.
LIGHTINGS = {
    "indoor_normal": Lighting("indoor_normal", "indoor", 1200.0, 0.0067),
    "indoor_low": Lighting("indoor_low", "indoor", 15.0, 0.0256),
    "outdoor_normal": Lighting("outdoor_normal", "outdoor", 10000.0),
    "outdoor_low": Lighting("outdoor_low", "outdoor", 25.0),
}


@dataclass(frozen=True)
class SensorModel:
    """Pixel constants of the synthetic camera (see the module docstring for each)."""

    threshold: float = 0.22
    threshold_sigma: float = 0.03
    refractory_us: int = 300
    dark_lux: float = 4.0
    shot_sigma: float = 0.06
    leak_rate_hz: float = 0.004
    shot_rate_hz: float = 0.005
    reference_lux: float = 1200.0
    on_fraction: float = 0.6
    frame_us: int = 2000

    def background_rate_hz(self, lux: float) -> float:
        """Background-activity rate per pixel: :math:`r_{leak} + r_{shot}\\sqrt{E_{ref}/E}`."""
        return self.leak_rate_hz + self.shot_rate_hz * np.sqrt(self.reference_lux / lux)


SENSOR = SensorModel()


class PixelArray:
    """The change-detecting pixels of one sensor: thresholds, references and event times.

    Parameters
    ----------
    log_start
        :math:`L` of the first frame ``[height, width]`` (every pixel starts reset to it).
    threshold_on, threshold_off
        Per-pixel contrast thresholds (same shape).
    refractory_us
        Minimum time between two events of one pixel.
    """

    def __init__(self, log_start: np.ndarray, threshold_on: np.ndarray,
                 threshold_off: np.ndarray, refractory_us: int) -> None:
        self.log_ref = np.array(log_start, np.float64)
        self.log_prev = self.log_ref.copy()
        self.threshold_on = np.asarray(threshold_on, np.float64)
        self.threshold_off = np.asarray(threshold_off, np.float64)
        self.last_us = np.full(self.log_ref.shape, -int(refractory_us), np.int64)
        self.refractory_us = int(refractory_us)

    def step(self, log_new: np.ndarray, box: tuple[int, int, int, int], t0_us: int,
             t1_us: int) -> tuple[np.ndarray, ...]:
        """Advance the pixels of ``box`` from ``t0_us`` to ``t1_us`` where ``L`` becomes
        ``log_new`` (shape of the box); returns the events ``(t, x, y, p)`` of the step."""
        y0, y1, x0, x1 = box
        ref = self.log_ref[y0:y1, x0:x1]
        prev = self.log_prev[y0:y1, x0:x1]
        diff = log_new - ref
        up = diff > 0
        thresh = np.where(up, self.threshold_on[y0:y1, x0:x1], self.threshold_off[y0:y1, x0:x1])
        n_cross = np.floor(np.abs(diff) / thresh).astype(np.int64)
        rows, cols = np.nonzero(n_cross)
        counts = n_cross[rows, cols]
        pix = np.repeat(np.arange(rows.size), counts)
        rank = np.arange(pix.size) - np.repeat(np.cumsum(counts) - counts, counts) + 1
        pixel_sign = np.where(up[rows, cols], 1.0, -1.0)
        sign = pixel_sign[pix]
        level = ref[rows, cols][pix] + sign * rank * thresh[rows, cols][pix]
        start, span = prev[rows, cols][pix], (log_new - prev)[rows, cols][pix]
        frac = np.clip((level - start) / np.where(span == 0, 1.0, span), 0.0, 1.0)
        t_raw = t0_us + np.floor(frac * (t1_us - t0_us)).astype(np.int64)
        t_ev = self._refractory_times(t_raw, rank, pix, self.last_us[y0:y1, x0:x1][rows, cols])
        keep = t_ev <= t1_us
        n_kept = np.bincount(pix[keep], minlength=rows.size)
        ref[rows, cols] += pixel_sign * n_kept * thresh[rows, cols]
        emitted = n_kept > 0
        last = self.last_us[y0:y1, x0:x1]
        last_t = np.full(rows.size, -1, np.int64)
        np.maximum.at(last_t, pix[keep], t_ev[keep])
        last[rows[emitted], cols[emitted]] = last_t[emitted]
        prev[...] = log_new
        return (t_ev[keep], (cols[pix] + x0)[keep], (rows[pix] + y0)[keep],
                (sign[keep] > 0).astype(np.uint8))

    def _refractory_times(self, t_raw: np.ndarray, rank: np.ndarray, pix: np.ndarray,
                          last_us: np.ndarray) -> np.ndarray:
        """:math:`t_k = \\max(t^{raw}_k, t_{k-1} + t_{refr})` per pixel, vectorized.

        Written as :math:`t_k - k t_{refr} = \\max(t_{last}, \\max_{i \\le k}(t^{raw}_i -
        i t_{refr}))`: a running maximum, kept within each pixel by a per-pixel offset.
        """
        if t_raw.size == 0:
            return t_raw
        refr = self.refractory_us
        shifted = t_raw - rank * refr
        shifted = np.maximum(shifted, last_us[pix])
        offset = pix.astype(np.int64) * (int(t_raw.max() - shifted.min()) + 1)
        running = np.maximum.accumulate(shifted + offset) - offset
        return running + rank * refr


def background_activity(rng: np.random.Generator, rate_hz: float, duration_us: int,
                        size: tuple[int, int], on_fraction: float) -> tuple[np.ndarray, ...]:
    """Poisson background events ``(t, x, y, p)``: ``rate_hz`` per pixel, uniform in space
    and time over ``[0, duration_us)``, ON with probability ``on_fraction``."""
    width, height = size
    n = rng.poisson(rate_hz * width * height * duration_us * 1e-6)
    return (rng.integers(0, duration_us, n), rng.integers(0, width, n),
            rng.integers(0, height, n), (rng.random(n) < on_fraction).astype(np.uint8))


def log_photocurrent(reflectance: np.ndarray, lux: float, sensor: SensorModel,
                     rng: np.random.Generator | None) -> np.ndarray:
    """:math:`\\log(E R + I_{dark})` plus shot noise (none when ``rng`` is None)."""
    current = lux * reflectance.astype(np.float64) + sensor.dark_lux
    log_i = np.log(current)
    if rng is not None:
        log_i += rng.standard_normal(log_i.shape) * (sensor.shot_sigma / np.sqrt(current))
    return log_i


@dataclass(frozen=True)
class SyntheticSample:
    """One rendered sample: events at camera resolution and what produced them."""

    stream: EventStream
    label: int
    kind: str
    lighting: str
    n_object_events: int
    n_noise_events: int
    speed_px_s: float | None = None
    """The main object's signed lateral image speed (``crossing`` only; :class:`Scene`)."""


@dataclass(frozen=True)
class Scene:
    """What one sample shows: the background, the objects (painted in order), the chassis
    shake (``crossing`` only) and the main object's signed lateral image speed in px/s
    (``crossing`` only; positive is left to right, i.e. label 0)."""

    background: np.ndarray
    objects: tuple
    shake: Shake | None
    speed_px_s: float | None


def draw_scene(rng: np.random.Generator, kind: str, side: int, outdoor: bool,
               size: tuple[int, int] = DAVIS346_SIZE, scenario: str = "crossing") -> Scene:
    """The first draws of a sample from ``rng``: its :class:`Scene` (:func:`render_sample`
    makes the same draws first, so a sample's scene is known without rendering its events)."""
    background = make_background(rng, size, outdoor)
    if scenario == "looming":
        return Scene(background, (random_object(rng, kind, side, outdoor, background),), None, None)
    scene = crossing_scene(rng, kind, side, background)
    return Scene(background, scene.objects, scene.shake, scene.speed_px_s)


def _disjoint(boxes: list) -> list:
    """The non-empty ``boxes`` with overlapping ones merged (each pixel stepped once a frame)."""
    out = [b for b in boxes if b is not None]
    merged = True
    while merged:
        merged = False
        for i in range(len(out)):
            for j in range(i + 1, len(out)):
                a, b = out[i], out[j]
                if a[0] < b[1] and b[0] < a[1] and a[2] < b[3] and b[2] < a[3]:
                    out[i] = union_box(a, b)
                    del out[j]
                    merged = True
                    break
            if merged:
                break
    return out


def _object_events(rng: np.random.Generator, pixels: PixelArray, background: np.ndarray,
                   objects: tuple, lighting: Lighting, sensor: SensorModel,
                   duration_us: int) -> list[tuple[np.ndarray, ...]]:
    """Step the pixels each object covers now or covered a frame ago; events per frame."""
    size = (background.shape[1], background.shape[0])
    frame_us = sensor.frame_us
    prev = [obj.box(0.0, size) for obj in objects]
    columns = []
    for t1_us in range(frame_us, duration_us + 1, frame_us):
        now = [obj.box(t1_us * 1e-6, size) for obj in objects]
        regions = _disjoint([union_box(a, b) for a, b in zip(prev, now)])
        prev = now
        for region in regions:
            patch = background[region[0]:region[1], region[2]:region[3]].copy()
            for obj in objects:
                obj.paint(patch, region, t1_us * 1e-6, size)
            log_new = log_photocurrent(patch, lighting.lux, sensor, rng)
            columns.append(pixels.step(log_new, region, t1_us - frame_us, t1_us))
    return columns


def shake_edge_events(log_background: np.ndarray, thresholds: np.ndarray, shake: Shake,
                      duration_us: int, sensor: SensorModel = SENSOR) -> tuple[np.ndarray, ...]:
    """Events of the static background's edges while the camera shakes.

    Linearised: :math:`L_j(t) = L_j - \\nabla L_j \\cdot \\delta(t)` (``np.gradient`` of the
    noise-free log image, :math:`\\delta` the shake offset). Only pixels whose swing
    :math:`2 (|\\partial_x L| \\max|\\delta_u| + |\\partial_y L| \\max|\\delta_v|)` can reach their
    smaller threshold are stepped, as their own :class:`PixelArray` (same thresholds and
    refractory period, no shot noise; object pixels are not excluded).
    ``thresholds`` is ``[2 (OFF, ON), height, width]``; returns ``(t, x, y, p)``.
    """
    grad_y, grad_x = np.gradient(log_background)
    peak = np.abs(shake.amplitude_px).sum(-1)
    swing = 2 * (np.abs(grad_x) * peak[0] + np.abs(grad_y) * peak[1])
    rows, cols = np.nonzero(swing >= thresholds.min(axis=0))
    if rows.size == 0:
        return tuple(np.zeros(0, np.int64) for _ in range(4))
    base, gx, gy = (a[rows, cols][None, :] for a in (log_background, grad_x, grad_y))

    def log_at(t_us: int) -> np.ndarray:
        du, dv = shake.offset(t_us * 1e-6)
        return base - gx * du - gy * dv

    pixels = PixelArray(log_at(0), thresholds[1][rows, cols][None, :],
                        thresholds[0][rows, cols][None, :], sensor.refractory_us)
    columns = [pixels.step(log_at(t1), (0, 1, 0, rows.size), t1 - sensor.frame_us, t1)
               for t1 in range(sensor.frame_us, duration_us + 1, sensor.frame_us)]
    t, index, _, p = (np.concatenate(c) for c in zip(*columns))
    keep = t < duration_us
    return t[keep], cols[index[keep]], rows[index[keep]], p[keep]


def render_sample(rng: np.random.Generator, kind: str, side: int, lighting: Lighting,
                  duration_ms: float = 100.0, sensor: SensorModel = SENSOR,
                  size: tuple[int, int] = DAVIS346_SIZE,
                  scenario: str = "crossing") -> SyntheticSample:
    """Render one approach and return its DAVIS346 events (time-sorted, t from 0).

    ``side`` is -1 (object comes from the left, label 0) or +1 (from the right, label 1).
    ``scenario`` picks the scene (:data:`SCENARIOS`). In ``crossing`` the background events
    (``n_noise_events``) also hold the lamp flicker, the hot pixels and the shaken edges.
    """
    if kind not in OBJECTS:
        raise ConfigError(f"object kind {kind!r} is not one of {OBJECTS}")
    if side not in (-1, 1):
        raise ConfigError(f"side={side} must be -1 (left) or +1 (right)")
    if scenario not in SCENARIOS:
        raise ConfigError(f"scenario {scenario!r} is not one of {SCENARIOS}")
    width, height = size
    scene = draw_scene(rng, kind, side, lighting.outdoor, size, scenario)
    background, objects, shake = scene.background, scene.objects, scene.shake
    duration_us = int(round(duration_ms * 1000))
    first = background.copy()
    for obj in objects:
        box = obj.box(0.0, size)
        if box is not None:
            obj.paint(first[box[0]:box[1], box[2]:box[3]], box, 0.0, size)
    thresholds = np.clip(sensor.threshold + sensor.threshold_sigma
                         * rng.standard_normal((2, height, width)), sensor.threshold / 3, None)
    pixels = PixelArray(log_photocurrent(first, lighting.lux, sensor, None), thresholds[1],
                        thresholds[0], sensor.refractory_us)
    columns = _object_events(rng, pixels, background, objects, lighting, sensor, duration_us)
    signal = ([np.concatenate(c) for c in zip(*columns)] if columns
              else [np.zeros(0, np.int64)] * 4)
    in_sample = signal[0] < duration_us  # the sample covers [0, duration)
    signal = [column[in_sample] for column in signal]
    noise = background_activity(rng, sensor.background_rate_hz(lighting.lux), duration_us,
                                size, sensor.on_fraction)
    if shake is not None:
        extra = (flicker_events(rng, background, lighting.flicker_rate_hz, duration_us),
                 hot_pixel_events(rng, size, duration_us),
                 shake_edge_events(log_photocurrent(background, lighting.lux, sensor, None),
                                   thresholds, shake, duration_us, sensor))
        noise = [np.concatenate(c) for c in zip(noise, *extra)]
    t, x, y, p = (np.concatenate([s, n]) for s, n in zip(signal, noise))
    order = np.argsort(t, kind="stable")
    events = make_events(t[order], x[order], y[order], p[order])
    stream = EventStream(events, width, height, f"synthetic:{kind}:{lighting.name}:{scenario}")
    return SyntheticSample(stream, 0 if side < 0 else 1, kind, lighting.name,
                           int(signal[0].size), int(noise[0].size), scene.speed_px_s)


def render_resized(rng: np.random.Generator, kind: str, side: int, lighting: Lighting,
                   duration_ms: float = 100.0, size: tuple[int, int] = PAPER_SIZE,
                   scenario: str = "crossing") -> SyntheticSample:
    """:func:`render_sample` followed by the events module's resize to ``size`` (128x128)."""
    sample = render_sample(rng, kind, side, lighting, duration_ms, scenario=scenario)
    return dataclasses.replace(sample, stream=resize_events(sample.stream, size))
