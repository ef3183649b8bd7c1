"""The paper's dual-state CUBA LIF neuron (Eq. 8) as a torch module over time-major tensors.

What is trained is what the chip runs:

* one step of delay per layer: the synapse output of step ``t`` reaches the neuron at
  ``t + 1`` (as lava-dl's ``delay_shift``), exactly like a spike hop on Loihi;
* the strict ``>`` threshold, reset to zero on a spike (current kept);
* decays live on the chip's 12-bit grid: ``current_decay`` must equal ``(4096 - (decayU+1)) /
  4096`` and ``voltage_decay`` ``(4096 - decayV) / 4096`` for some legal register, which the
  quantizer checks (0.75 and 0.96875 are exact);
* optional fixed-point mode (``state_quantum``): states are rounded toward zero to multiples of
  the quantum after each decay, as the chip does on its integer states. With the quantum set
  from a quantized graph (:func:`snncompiler.nn.fixed_point.match_chip`), a model whose
  parameters lie on the quantization grid spikes exactly as the chip does.

The surrogate gradient is Eq. 19, the spike escape rate
:math:`\\partial O / \\partial V = \\frac{1}{\\tau_d} \\exp(-|V - \\theta| / \\tau_n)` with
:math:`\\tau_n = 1`, :math:`\\tau_d = 1.25`.
"""

from __future__ import annotations

import torch
from torch import nn

#: Table 3 of the paper.
CURRENT_DECAY = 0.75
VOLTAGE_DECAY = 0.96875
THRESHOLD = 0.8
#: Eq. 19.
SURROGATE_TAU_N = 1.0
SURROGATE_TAU_D = 1.25


class SpikeEscape(torch.autograd.Function):
    r"""Heaviside forward (:math:`V > \theta`), spike-escape-rate surrogate backward (Eq. 19)."""

    @staticmethod
    def forward(ctx, v: torch.Tensor, threshold: float, tau_n: float, tau_d: float) -> torch.Tensor:
        ctx.save_for_backward(v)
        ctx.threshold, ctx.tau_n, ctx.tau_d = threshold, tau_n, tau_d
        return (v > threshold).to(v.dtype)

    @staticmethod
    def backward(ctx, grad_out: torch.Tensor):
        (v,) = ctx.saved_tensors
        rho = torch.exp(-(v - ctx.threshold).abs() / ctx.tau_n) / ctx.tau_d
        return grad_out * rho, None, None, None


def _round_ste(x: torch.Tensor) -> torch.Tensor:
    """Round to the nearest integer in the forward pass, identity gradient."""
    return x + (torch.round(x) - x).detach()


def _trunc_ste(x: torch.Tensor) -> torch.Tensor:
    """Round toward zero in the forward pass, identity gradient."""
    return x + (torch.trunc(x) - x).detach()


def delay_one_step(x: torch.Tensor) -> torch.Tensor:
    """Shift a time-major tensor one step later: ``y[0] = 0, y[t] = x[t-1]``."""
    return torch.cat([torch.zeros_like(x[:1]), x[:-1]], dim=0)


class CubaLIF(nn.Module):
    r"""Dual-state LIF over ``[T, B, ...]`` synapse outputs, returning ``[T, B, ...]`` spikes.

    .. math::
        I'[t] = I[t-1] \\
        C[t] = d_c C[t-1] + I'[t] \\
        V[t] = d_v V[t-1] (1 - O[t-1]) + C[t] + b, \quad V = 0 \text{ while refractory} \\
        O[t] = V[t] > \theta

    Parameters
    ----------
    current_decay, voltage_decay, threshold
        :math:`d_c, d_v, \theta` (Table 3 defaults).
    bias_shape
        Shape of a learnable per-neuron bias :math:`b` (added to V every step, as Loihi's
        bias is); None for no bias.
    refractory_steps
        Loihi's refractDelay: after a spike, V is held at 0 for ``refractory_steps - 1`` steps
        (1 gives Eq. 8 exactly).
    """

    def __init__(self, current_decay: float = CURRENT_DECAY, voltage_decay: float = VOLTAGE_DECAY,
                 threshold: float = THRESHOLD, bias_shape: tuple[int, ...] | None = None,
                 refractory_steps: int = 1, tau_n: float = SURROGATE_TAU_N,
                 tau_d: float = SURROGATE_TAU_D) -> None:
        super().__init__()
        self.current_decay = float(current_decay)
        self.voltage_decay = float(voltage_decay)
        self.threshold = float(threshold)
        self.refractory_steps = int(refractory_steps)
        self.tau_n, self.tau_d = float(tau_n), float(tau_d)
        self.bias = nn.Parameter(torch.zeros(bias_shape)) if bias_shape is not None else None
        self.state_quantum: float | None = None

    def extra_repr(self) -> str:
        return (f"current_decay={self.current_decay}, voltage_decay={self.voltage_decay}, "
                f"threshold={self.threshold}, refractory_steps={self.refractory_steps}, "
                f"bias={'yes' if self.bias is not None else 'no'}")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = delay_one_step(x)
        bias = self.bias
        threshold, tau_n, tau_d = self.threshold, self.tau_n, self.tau_d
        quantum = self.state_quantum
        if quantum is not None:
            # Fixed point: every state in integer units of the quantum, decays truncated.
            x = _round_ste(x / quantum)
            bias = None if bias is None else _round_ste(bias / quantum)
            threshold = round(threshold / quantum)
            tau_n, tau_d = tau_n / quantum, tau_d / quantum
        current = torch.zeros_like(x[0])
        voltage = torch.zeros_like(x[0])
        # With refractory_steps = 1 no step is ever held (the count is back to 0 when read).
        held = self.refractory_steps > 1
        refractory = torch.zeros_like(x[0], dtype=torch.int64)
        spikes = []
        for x_t in x:
            current = current * self.current_decay
            voltage = voltage * self.voltage_decay
            if quantum is not None:
                current, voltage = _trunc_ste(current), _trunc_ste(voltage)
            current = current + x_t
            voltage = voltage + current if bias is None else voltage + current + bias
            if held:
                voltage = torch.where(refractory > 0, torch.zeros_like(voltage), voltage)
            spike = SpikeEscape.apply(voltage, threshold, tau_n, tau_d)
            voltage = voltage * (1 - spike)
            if held:
                refractory = torch.where(spike > 0, self.refractory_steps, refractory)
                refractory = (refractory - 1).clamp(min=0)
            spikes.append(spike)
        return torch.stack(spikes)
