r"""The frame-based baselines of the paper's comparison: EF-ANN and EST-ANN (section IV-A).

Both end in the same float CNN, :func:`dodge_cnn`: DodgeNet's topology (Table 2) with ReLU
units, float weights and biases, and two logits:

    AvgPool 4 -> Conv 3x3 C->16 pad 1, ReLU -> AvgPool 2 -> Conv 3x3 16->32 pad 1, ReLU
    -> AvgPool 2 -> FC 2048->512, ReLU -> FC 512->2

(DodgeNet's spiking layers after the pools have no ReLU counterpart: a ReLU of an average of
non-negative values is the identity).

* **EF-ANN**: :math:`C = 2`, the standardised event frame of
  :func:`~snncompiler.dodging.inputs.standardised_frame`.
* **EST-ANN** (Gehrig et al. 2019, "End-to-End Learning of Representations for Asynchronous
  Event-Based Data", their reference code's ``QuantizationLayer``): the event spike tensor

  .. math:: V[p, b, y, x] = \sum_{e:\,(x_e, y_e, p_e) = (x, y, p)}
            \tau_e \, k\!\left(\tau_e - \frac{b}{B - 1}\right), \qquad b = 0 \dots B - 1,

  with :math:`\tau_e` the event's timestamp normalised to the window
  (:func:`~snncompiler.dodging.inputs.window_points`) and :math:`k` a learnt kernel, an MLP
  1 -> 100 -> 100 -> 1 with LeakyReLU(0.1) (the reference's ``mlp_layers=[1, 100, 100, 1]``),
  initialised, as there, by fitting it to the trilinear kernel
  :math:`\max(0, 1 - (B - 1)|u|)` (:func:`fit_trilinear`). :math:`B = 9` (the reference's
  voxel dimension ``(9, H, W)``). The tensor's :math:`2B = 18` channels feed the CNN
  (:math:`C = 18`); kernel and CNN are trained together, end to end.
"""

from __future__ import annotations

import torch
from torch import nn

#: Gehrig et al.'s reference: 9 temporal bins, kernel MLP 1-100-100-1, LeakyReLU(0.1).
EST_BINS = 9
EST_MLP = (1, 100, 100, 1)
EST_SLOPE = 0.1
N_CLASSES = 2


def dodge_cnn(in_channels: int) -> nn.Sequential:
    """DodgeNet's topology as a float ReLU CNN on ``[B, in_channels, 128, 128]`` (module
    docstring); returns logits ``[B, 2]``."""
    return nn.Sequential(
        nn.AvgPool2d(4),
        nn.Conv2d(in_channels, 16, 3, padding=1), nn.ReLU(),
        nn.AvgPool2d(2),
        nn.Conv2d(16, 32, 3, padding=1), nn.ReLU(),
        nn.AvgPool2d(2),
        nn.Flatten(),
        nn.Linear(32 * 8 * 8, 512), nn.ReLU(),
        nn.Linear(512, N_CLASSES))


def trilinear_kernel(u: torch.Tensor, n_bins: int) -> torch.Tensor:
    """:math:`\\max(0, 1 - (B - 1)|u|)`, the kernel the EST MLP starts from."""
    return torch.clamp(1.0 - (n_bins - 1) * u.abs(), min=0.0)


class KernelMLP(nn.Module):
    """The learnt kernel :math:`k(u)`: an MLP over one scalar (module docstring)."""

    def __init__(self, widths: tuple[int, ...] = EST_MLP, slope: float = EST_SLOPE) -> None:
        super().__init__()
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(widths[:-1], widths[1:]))
        self.activation = nn.LeakyReLU(negative_slope=slope)

    def forward(self, u: torch.Tensor) -> torch.Tensor:
        x = u.reshape(-1, 1)
        for layer in self.layers[:-1]:
            x = self.activation(layer(x))
        return self.layers[-1](x).reshape(u.shape)


#: The reference's initialisation: this many Adam steps of 1000 points.
EST_FIT_STEPS = 1000


def fit_trilinear(kernel: KernelMLP, n_bins: int, steps: int | None = None, seed: int = 0,
                  points: int = 1000) -> float:
    """Fit ``kernel`` to :func:`trilinear_kernel` on :math:`u \\in [-1, 1]` (Adam, lr 0.01,
    ``steps`` (default :data:`EST_FIT_STEPS`) batches of ``points`` seeded uniform points, as
    the reference's initialisation); returns the final mean squared error."""
    gen = torch.Generator().manual_seed(seed)
    optimizer = torch.optim.Adam(kernel.parameters(), lr=1e-2)
    loss = torch.zeros(())
    for _ in range(EST_FIT_STEPS if steps is None else steps):
        u = torch.rand(points, generator=gen) * 2 - 1
        loss = ((kernel(u) - trilinear_kernel(u, n_bins)) ** 2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    return float(loss.detach())


class EventSpikeTensor(nn.Module):
    """Events ``[n, 5]`` rows ``(x, y, tau, p, sample)`` -> EST ``[n_samples, 2B, H, W]``."""

    def __init__(self, n_bins: int = EST_BINS, height: int = 128, width: int = 128) -> None:
        super().__init__()
        self.n_bins, self.height, self.width = n_bins, height, width
        self.kernel = KernelMLP()

    def forward(self, points: torch.Tensor, n_samples: int) -> torch.Tensor:
        b_count, h, w = self.n_bins, self.height, self.width
        x, y, tau, p, sample = (points[:, i] for i in range(5))
        base = (x + w * y).long() + (h * w * b_count) * (p.long() + 2 * sample.long())
        grid = points.new_zeros(n_samples * 2 * b_count * h * w)
        for b in range(b_count):
            values = tau * self.kernel(tau - b / max(b_count - 1, 1))
            grid = grid.index_add(0, base + h * w * b, values)
        return grid.reshape(n_samples, 2 * b_count, h, w)


class ESTNet(nn.Module):
    """EST-ANN: :class:`EventSpikeTensor` then :func:`dodge_cnn` (``2B`` channels)."""

    def __init__(self, n_bins: int = EST_BINS) -> None:
        super().__init__()
        self.est = EventSpikeTensor(n_bins)
        self.cnn = dodge_cnn(2 * n_bins)

    def forward(self, points: torch.Tensor, n_samples: int) -> torch.Tensor:
        return self.cnn(self.est(points, n_samples))


def build_ef_ann() -> nn.Sequential:
    """A freshly initialised EF-ANN (seed torch for reproducible weights)."""
    return dodge_cnn(2)


def build_est_ann(n_bins: int = EST_BINS, seed: int = 0, fit_kernel: bool = True) -> ESTNet:
    """A freshly initialised EST-ANN, its kernel fitted to the trilinear one (seeded; skip
    the fit with ``fit_kernel=False`` when trained weights are loaded next)."""
    model = ESTNet(n_bins)
    if fit_kernel:
        fit_trilinear(model.est.kernel, n_bins, seed=seed)
    return model


def cnn_macs(cnn: nn.Sequential, size: int = 128) -> int:
    """Multiply-accumulates of :func:`dodge_cnn` per inference (convolutions, linear layers)."""
    macs, side = 0, size
    for layer in cnn:
        if isinstance(layer, nn.AvgPool2d):
            side //= int(layer.kernel_size)
        elif isinstance(layer, nn.Conv2d):
            macs += side * side * layer.weight.numel()
        elif isinstance(layer, nn.Linear):
            macs += layer.weight.numel()
    return macs


def kernel_macs(n_events: float, n_bins: int = EST_BINS, widths: tuple[int, ...] = EST_MLP) -> float:
    """Multiply-accumulates of the EST kernel: every event through the MLP once per bin."""
    return n_events * n_bins * sum(a * b for a, b in zip(widths[:-1], widths[1:]))
