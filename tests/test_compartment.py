"""compartment_step against a literal, scalar transcription of DESIGN section 3."""

from __future__ import annotations

import numpy as np

from snncompiler.ir.qgraph import CompartmentParams
from snncompiler.sim.compartment import CompartmentConstants, compartment_step

DECAY_BITS, CURRENT_BITS = 12, 23
VMIN, VMAX = -(2**23) + 1, 2**23 - 1


def wrap(x: int, bits: int) -> int:
    modulus = 2 ** (bits + 1)
    x = x % modulus
    return x - modulus if x >= 2**bits else x


def rtz(x: int, multiplier: int) -> int:
    q = abs(x) * multiplier // 4096
    return q if x >= 0 else -q


class SlowCompartment:
    """One compartment, Python ints, following DESIGN section 3 line by line."""

    def __init__(self, decay_u, decay_v, vth_mant, refract, bias_mant, bias_exp):
        self.decay_u, self.decay_v, self.vth = decay_u, decay_v, vth_mant * 64
        self.refract, self.bias = refract, bias_mant * 2**bias_exp
        self.u = self.v = self.counter = 0

    def step(self, q: int) -> bool:
        self.u = wrap(rtz(self.u, 4096 - (self.decay_u + 1)) + q, CURRENT_BITS)
        u2 = wrap(self.u + self.bias, CURRENT_BITS)
        self.v = min(max(rtz(self.v, 4096 - self.decay_v) + u2, VMIN), VMAX)
        if self.counter > 0:
            self.v = 0
        spike = self.v > self.vth
        if spike:
            self.v = 0
            self.counter = self.refract
        self.counter = max(self.counter - 1, 0)
        return spike


def test_step_matches_slow_oracle_with_bias_refractory_and_saturation():
    rng = np.random.default_rng(7)
    regs = _regs()
    for trial in range(30):
        n = 16
        decay_u, decay_v = int(rng.integers(0, 4096)), int(rng.integers(0, 4096))
        vth = int(rng.integers(1, 131072))
        refract = int(rng.integers(1, 64))
        bias = rng.integers(-4095, 4096, n)
        bias_exp = int(rng.integers(0, 8))
        params = CompartmentParams(decay_u, decay_v, vth, refract, bias, bias_exp)
        constants = CompartmentConstants.from_params(params, n, regs, VMIN, VMAX)
        slow = [SlowCompartment(decay_u, decay_v, vth, refract, int(b), bias_exp) for b in bias]
        u = v = ref = np.zeros(n, np.int64)
        # Inputs up to the 21-bit q range drive u into its 23-bit wrap and v into the clip.
        big = 2**21 - 1
        for t in range(60):
            q = rng.integers(-big, big, n) * (rng.random(n) < 0.5)
            u, v, ref, spiked = compartment_step(u, v, ref, q, constants)
            expected = [c.step(int(qi)) for c, qi in zip(slow, q)]
            assert spiked.tolist() == expected, (trial, t)
            assert u.tolist() == [c.u for c in slow]
            assert v.tolist() == [c.v for c in slow]
            assert ref.tolist() == [c.counter for c in slow]


def test_refractory_delay_one_gives_no_dead_step():
    regs = _regs()
    params = CompartmentParams(4095, 4095, 1, 1, np.zeros(0, np.int64), 0)
    c = CompartmentConstants.from_params(params, 1, regs, VMIN, VMAX)
    u = v = ref = np.zeros(1, np.int64)
    spikes = []
    for _ in range(4):  # q = 100 each step, decays wipe state: spikes every step
        u, v, ref, s = compartment_step(u, v, ref, np.array([100]), c)
        spikes.append(bool(s[0]))
    assert spikes == [True, True, True, True]
    params3 = CompartmentParams(4095, 4095, 1, 3, np.zeros(0, np.int64), 0)
    c3 = CompartmentConstants.from_params(params3, 1, regs, VMIN, VMAX)
    u = v = ref = np.zeros(1, np.int64)
    spikes = []
    for _ in range(6):
        u, v, ref, s = compartment_step(u, v, ref, np.array([100]), c3)
        spikes.append(bool(s[0]))
    assert spikes == [True, False, False, True, False, False]


def test_threshold_is_strict():
    regs = _regs()
    params = CompartmentParams(4095, 4095, 2, 1, np.zeros(0, np.int64), 0)
    c = CompartmentConstants.from_params(params, 2, regs, VMIN, VMAX)
    z = np.zeros(2, np.int64)
    _, _, _, s = compartment_step(z, z, z, np.array([128, 129]), c)
    assert s.tolist() == [False, True]


def _regs():
    from snncompiler.target import load_target
    return load_target("wolf-mountain").chip.registers
