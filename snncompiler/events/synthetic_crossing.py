"""The ``crossing`` scenario: an object that approaches *and* moves across the view.

In the ``looming`` scenario (:func:`~snncompiler.events.synthetic_scene.random_object`) an
object on a collision course keeps its bearing, so its side of the image gives the label away.
Here the label is the sign of the object's **lateral image motion** (left-to-right = "from the
left", ``side = -1``, label 0) and *where* it is carries no information about it.

**Trajectory (image space).** With the anchor time :data:`ANCHOR_S` = ``t_a``,

.. math:: u(t) = u_a + s\\,(t - t_a) + \\delta_u(t), \\qquad
          Z(t) = Z_a - c\\,(t - t_a),

``u_a`` uniform over the whole width for both labels, ``s = -side * |s|`` the lateral image
speed, ``c`` the approach speed, and for a ball
:math:`v(t) = v_a + w (t - t_a) + \\tfrac12 (g f / Z_a)(t - t_a)^2 + \\delta_v(t)` (gravity's
image term); a person's feet stay on the ground, :math:`v = c_y + f H_{cam} / Z(t)`. The 3-D
point is the back-projection :math:`X = (u - c_x) Z / f`. ``t_a`` = 67.5 ms lies midway between
the centres of the 100 ms window (50 ms) and the 30 ms window (85 ms) of a 100 ms sample, so a
window's mean position differs between the labels by at most :math:`17.5\\,\\mathrm{ms}\\cdot|s|`
(the position-only check, :mod:`snncompiler.dodging.shortcut`, measures what is left).
The depth ``Z_a`` is drawn per sample, so a window falls at a random phase of the approach.

**Speeds** (:class:`CrossingParams`, DAVIS346 pixels; x 128/346 for the network's input):
balls ``|s|`` log-uniform in 90-1200 px/s, i.e. 1.0-13 px per 30 ms and 3.3-44 px per 100 ms
at 128 x 128 (the paper's slow and fast failure cases); people walk across at 0.5-1.5 m/s
(``|s| = f V_x / Z``).

**Realism** (all seeded, all label-independent):

* *camera shake* :math:`\\delta(t) = \\sum_{k=1}^{2} A_k \\sin(2\\pi f_k t + \\phi_k)` per axis,
  ``A_k`` 0.05-0.15 px, ``f_k`` 5-15 Hz, added to every object (and, in
  :func:`~snncompiler.events.synthetic.render_sample`, to the background edges). Its peak
  speed :math:`2\\pi \\sum_k A_k f_k \\le 29` px/s stays below the slowest ball (90 px/s),
  so the sign of a ball's lateral motion is the label at every instant;
* *a distractor* in ``distractor_probability`` = 30% of the samples: a ball farther away
  (4-7 m), not approaching, moving sideways in a random direction at 15-50% of the main
  object's image speed;
* *100 Hz lamp flicker* indoors (:func:`flicker_events`) and *hot pixels*
  (:func:`hot_pixel_events`), added as events; rates in the lighting table
  (:data:`~snncompiler.events.synthetic.LIGHTINGS`) and here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from snncompiler.events.synthetic_scene import (FOCAL_LENGTH_PX, GRAVITY_M_S2, Ball, Human,
                                                _contrasting, _level_at)

#: Anchor time of the trajectory (s): where the position is uniform for both labels.
ANCHOR_S = 0.0675


@dataclass(frozen=True)
class CrossingParams:
    """Ranges of the crossing scenario (pixels are DAVIS346 pixels, 346 x 260)."""

    ball_speed_px_s: tuple[float, float] = (90.0, 1200.0)  # log-uniform
    ball_depth_m: tuple[float, float] = (1.6, 3.0)
    ball_radius_m: tuple[float, float] = (0.03, 0.056)
    ball_approach_m_s: tuple[float, float] = (1.0, 4.0)
    ball_vertical_px_s: float = 150.0  # w uniform in +- this
    human_lateral_m_s: tuple[float, float] = (0.5, 1.5)
    human_approach_m_s: tuple[float, float] = (0.3, 1.5)
    human_depth_m: tuple[float, float] = (3.2, 4.8)
    camera_height_m: tuple[float, float] = (0.3, 0.45)
    contrast: tuple[float, float] = (1.3, 2.0)
    shake_amplitude_px: tuple[float, float] = (0.1, 0.3)
    shake_freq_hz: tuple[float, float] = (5.0, 15.0)
    distractor_probability: float = 0.3
    distractor_speed_ratio: tuple[float, float] = (0.15, 0.5)
    distractor_depth_m: tuple[float, float] = (4.0, 7.0)
    hot_pixel_fraction: float = 1e-4
    hot_pixel_rate_hz: tuple[float, float] = (20.0, 200.0)  # log-uniform per hot pixel
    hot_pixel_on_probability: float = 0.8
    flicker_hz: float = 100.0
    flicker_jitter_us: float = 400.0


CROSSING = CrossingParams()


@dataclass(frozen=True)
class Shake:
    """Chassis shake: :math:`\\delta(t) = \\sum_k A_k \\sin(2 \\pi f_k t + \\phi_k)` per axis.

    ``amplitude_px``, ``freq_hz`` and ``phase`` are ``[2 axes (u, v), n components]``.
    """

    amplitude_px: np.ndarray
    freq_hz: np.ndarray
    phase: np.ndarray

    def offset(self, t_s: float | np.ndarray) -> np.ndarray:
        """``(du, dv)`` at ``t_s`` (shape ``[2]`` or ``[2, len(t_s)]``)."""
        t = np.asarray(t_s, np.float64)[..., None, None]
        arg = 2 * np.pi * self.freq_hz * t + self.phase
        return np.moveaxis((self.amplitude_px * np.sin(arg)).sum(-1), -1, 0)


def random_shake(rng: np.random.Generator, params: CrossingParams = CROSSING) -> Shake:
    """A random :class:`Shake` of two components per axis within ``params``' ranges."""
    return Shake(rng.uniform(*params.shake_amplitude_px, (2, 2)) / 2,  # A_k: half the range
                 rng.uniform(*params.shake_freq_hz, (2, 2)), rng.uniform(0, 2 * np.pi, (2, 2)))


@dataclass(frozen=True)
class ImageTrajectory:
    """The image-space path of the module docstring; :meth:`position` gives the 3-D point.

    ``ground_m`` set: the point stays at camera-frame height ``Y = ground_m`` (a walker's
    feet) and ``v`` follows from the projection; otherwise ``v`` is the ball's image path.
    """

    anchor_uv: tuple[float, float]
    velocity_px_s: tuple[float, float]
    accel_px_s2: float
    depth_m: float
    approach_m_s: float
    size: tuple[int, int]
    shake: Shake | None = None
    ground_m: float | None = None
    anchor_s: float = ANCHOR_S

    def position(self, t_s: float) -> np.ndarray:
        dt = t_s - self.anchor_s
        width, height = self.size
        du, dv = self.shake.offset(t_s) if self.shake is not None else (0.0, 0.0)
        u = self.anchor_uv[0] + self.velocity_px_s[0] * dt + du
        z = self.depth_m - self.approach_m_s * dt
        if self.ground_m is not None:
            v = height / 2 + FOCAL_LENGTH_PX * self.ground_m / z + dv
        else:
            v = self.anchor_uv[1] + self.velocity_px_s[1] * dt + 0.5 * self.accel_px_s2 * dt ** 2 + dv
        return np.array([(u - width / 2) * z / FOCAL_LENGTH_PX,
                         (v - height / 2) * z / FOCAL_LENGTH_PX, z])

    @property
    def velocity_m_s(self) -> np.ndarray:
        """Camera-frame velocity at the anchor (a walker's heading)."""
        return np.array([self.velocity_px_s[0] * self.depth_m / FOCAL_LENGTH_PX, 0.0,
                         -self.approach_m_s])


def _log_uniform(rng: np.random.Generator, bounds: tuple[float, float]) -> float:
    return float(np.exp(rng.uniform(np.log(bounds[0]), np.log(bounds[1]))))


def _balanced_contrast(rng: np.random.Generator, level: float,
                       factor: tuple[float, float]) -> float:
    """Brighter or darker than ``level`` with probability 1/2 each, by ``factor``: the
    polarity pattern of a moving edge then says nothing about the direction on its own."""
    k = rng.uniform(*factor)
    return float(min(level * k, 0.98) if rng.random() < 0.5 else level / k)


@dataclass(frozen=True)
class CrossingScene:
    """The objects of one sample (painted in this order: the distractor first) and the shake."""

    objects: tuple
    shake: Shake
    speed_px_s: float  # signed lateral image speed of the main object


def crossing_scene(rng: np.random.Generator, kind: str, side: int, background: np.ndarray,
                   params: CrossingParams = CROSSING) -> CrossingScene:
    """A random crossing scene: the main ``kind`` object moving against ``side`` (module
    docstring), the camera shake and, in some samples, a distractor ball."""
    height, width = background.shape
    size = (width, height)
    shake = random_shake(rng, params)
    u_a = rng.uniform(0.0, width)
    if kind == "ball":
        speed = -side * _log_uniform(rng, params.ball_speed_px_s)
        depth = rng.uniform(*params.ball_depth_m)
        traj = ImageTrajectory((u_a, height * rng.uniform(0.2, 0.8)),
                               (speed, rng.uniform(-1, 1) * params.ball_vertical_px_s),
                               GRAVITY_M_S2 * FOCAL_LENGTH_PX / depth, depth,
                               rng.uniform(*params.ball_approach_m_s), size, shake)
        main = Ball(traj, rng.uniform(*params.ball_radius_m),
                    _balanced_contrast(rng, _level_at(background, traj, size), params.contrast))
    else:
        depth = rng.uniform(*params.human_depth_m)
        speed = -side * rng.uniform(*params.human_lateral_m_s) * FOCAL_LENGTH_PX / depth
        traj = ImageTrajectory((u_a, 0.0), (speed, 0.0), 0.0, depth,
                               rng.uniform(*params.human_approach_m_s), size, shake,
                               ground_m=rng.uniform(*params.camera_height_m))
        level = _level_at(background, traj, size, up_px=60)
        tones = tuple(_balanced_contrast(rng, level, params.contrast) for _ in range(3))
        main = Human(traj, rng.uniform(1.55, 1.9), rng.uniform(0.8, 1.2),
                     rng.uniform(0, 2 * np.pi), tones)
    objects = (main,)
    if rng.random() < params.distractor_probability:
        d_depth = rng.uniform(*params.distractor_depth_m)
        d_speed = (rng.choice((-1.0, 1.0)) * abs(speed)
                   * rng.uniform(*params.distractor_speed_ratio))
        d_traj = ImageTrajectory((rng.uniform(0.0, width), height * rng.uniform(0.15, 0.6)),
                                 (d_speed, 0.0), 0.0, d_depth, 0.0, size, shake)
        distractor = Ball(d_traj, rng.uniform(0.08, 0.2),
                          _contrasting(rng, _level_at(background, d_traj, size)))
        objects = (distractor, main)
    return CrossingScene(objects, shake, float(speed))


def flicker_events(rng: np.random.Generator, reflectance: np.ndarray, rate_hz: float,
                   duration_us: int, params: CrossingParams = CROSSING) -> tuple[np.ndarray, ...]:
    """Lamp flicker: events ``(t, x, y, p)`` at ``rate_hz`` per pixel on average.

    A lamp on 50 Hz mains brightens and dims at ``f`` = 100 Hz. In half period ``k``
    (:math:`[k / 2f, (k + 1) / 2f)`, ON while brightening for even ``k``, OFF for odd ``k``)
    :math:`n_k \\sim \\mathrm{Poisson}(r N / 2f)` pixels fire, chosen with probability
    proportional to their reflectance (bright surfaces flicker most), at the half period's
    steepest point :math:`(k + \\tfrac12) / 2f` plus Gaussian jitter ``flicker_jitter_us``.
    """
    height, width = reflectance.shape
    half_us = 1e6 / (2 * params.flicker_hz)
    n_half = int(np.ceil(duration_us / half_us))
    if rate_hz <= 0 or n_half == 0:
        return tuple(np.zeros(0, np.int64) for _ in range(4))
    counts = rng.poisson(rate_hz * width * height * half_us * 1e-6, n_half)
    k = np.repeat(np.arange(n_half), counts)
    weights = reflectance.reshape(-1).astype(np.float64)
    pix = rng.choice(weights.size, size=k.size, p=weights / weights.sum())
    t = np.floor((k + 0.5) * half_us + rng.normal(0.0, params.flicker_jitter_us, k.size))
    keep = (t >= 0) & (t < duration_us)
    return (t[keep].astype(np.int64), (pix % width)[keep], (pix // width)[keep],
            (k[keep] % 2 == 0).astype(np.uint8))


def hot_pixel_events(rng: np.random.Generator, size: tuple[int, int], duration_us: int,
                     params: CrossingParams = CROSSING) -> tuple[np.ndarray, ...]:
    """Hot pixels: ``hot_pixel_fraction`` of the pixels fire Poisson events at their own rate
    (log-uniform in ``hot_pixel_rate_hz``), each with a fixed polarity (ON with probability
    ``hot_pixel_on_probability``); returns ``(t, x, y, p)``."""
    width, height = size
    n_hot = rng.binomial(width * height, params.hot_pixel_fraction)
    pix = rng.choice(width * height, size=n_hot, replace=False)
    rates = np.exp(rng.uniform(*np.log(params.hot_pixel_rate_hz), n_hot))
    polarity = (rng.random(n_hot) < params.hot_pixel_on_probability).astype(np.uint8)
    counts = rng.poisson(rates * duration_us * 1e-6)
    which = np.repeat(np.arange(n_hot), counts)
    t = rng.integers(0, duration_us, which.size)
    return t, pix[which] % width, pix[which] // width, polarity[which]
