"""The LSTM release classifier (paper Sec. V, Fig. 3) and its CPU-sized variant.

Paper: an LSTM over the last 500 FT readings (input size 6, hidden 512, one layer), its
last time step through Linear 512→256, ReLU, Linear 256→2 and a Sigmoid; targets are
one-hot [do not open, open] with binary cross-entropy. The module returns the two
logits; `probability_open` applies the Sigmoid, and training uses
`BCEWithLogitsLoss`, which is the paper's Sigmoid + BCE computed stably.

The input is the raw window in N and N·m. Inside the module it is referenced (minus
the episode's starting wrench, given as `reference`, or minus the mean of the window's
own first readings), average-pooled in time for the CPU variant (500 readings at
500 Hz → 50 steps at 50 Hz), given the magnitude of its force change as a seventh
channel (`force_change_channel`), and normalized with per-channel statistics fitted
on the training split (stored as buffers, so they travel with the weights).
"""

from __future__ import annotations

from typing import Literal

import torch
from pydantic import Field
from torch import nn

from handover_core.config import StrictModel

N_CHANNELS = 6


class LSTMConfig(StrictModel):
    """Shape of the LSTM classifier. Defaults: the CPU variant; paper: 512/256/pool 1."""

    hidden_size: int = Field(64, ge=1, description="LSTM hidden units (paper: 512)")
    num_layers: int = Field(1, ge=1, description="stacked LSTM layers (paper: 1)")
    head_size: int = Field(256, ge=1, description="hidden units of the head (paper: 256)")
    pool: int = Field(10, ge=1, description="readings averaged per LSTM step (paper: 1)")
    reference: Literal["none", "episode_start", "window_start"] = Field(
        "episode_start",
        description=(
            "subtract from the input the episode's starting wrench (episode_start), the "
            "mean of the window's first `reference_readings` (window_start) or nothing "
            "(none, the paper)"
        ),
    )
    reference_readings: int = Field(
        50, ge=1, description="readings averaged into the window_start reference"
    )
    force_change_channel: bool = Field(
        False,
        description=(
            "append |F - F_ref| (N) of the referenced, pooled force as a seventh input: "
            "the size of the pull whatever its direction in the sensor frame"
        ),
    )

    @property
    def input_size(self) -> int:
        return N_CHANNELS + int(self.force_change_channel)

    def build(self, sequence_length: int) -> ReleaseLSTM:
        if self.reference == "window_start" and self.reference_readings > sequence_length:
            raise ValueError("reference_readings must not exceed the window")
        return ReleaseLSTM(
            self.hidden_size,
            self.num_layers,
            self.head_size,
            self.pool,
            sequence_length,
            self.reference_readings if self.reference == "window_start" else 0,
            self.force_change_channel,
        )


class ReleaseLSTM(nn.Module):
    """LSTM → Linear → ReLU → Linear(2) over one window of FT readings."""

    def __init__(
        self,
        hidden_size: int,
        num_layers: int,
        head_size: int,
        pool: int,
        sequence_length: int,
        window_reference: int = 0,
        force_change_channel: bool = False,
    ) -> None:
        super().__init__()
        if sequence_length % pool:
            raise ValueError(f"sequence_length {sequence_length} is not a multiple of pool {pool}")
        self.pool = pool
        self.sequence_length = sequence_length
        # > 0: the window minus the mean of its first `window_reference` readings. The
        # wrist offset drifts by several newtons over a recording (median 2.8 N from the
        # episode start in the shared set) while a pull changes the force by ~10 N in
        # 0.2-0.3 s, so a reference 1 s back sees the pull and not the drift.
        self.window_reference = window_reference
        # The pull turns the force in a direction set by the object and the gripper's
        # mounting (the shared recordings hold 12 object/pose setups): its magnitude
        # is the one quantity every setup shares, and the trees get it as a feature.
        self.force_change_channel = force_change_channel
        n_in = N_CHANNELS + int(force_change_channel)
        self.register_buffer("norm_mean", torch.zeros(n_in))
        self.register_buffer("norm_std", torch.ones(n_in))
        self.lstm = nn.LSTM(n_in, hidden_size, num_layers=num_layers, batch_first=True)
        self.head = nn.Sequential(
            nn.Linear(hidden_size, head_size), nn.ReLU(), nn.Linear(head_size, 2)
        )

    def set_normalization(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        self.norm_mean.copy_(mean)
        self.norm_std.copy_(std)

    def forward(self, window: torch.Tensor, reference: torch.Tensor | None = None) -> torch.Tensor:
        """`window` (B, L, 6) raw readings; `reference` (B, 6) subtracted first → logits (B, 2)."""
        x = window
        if self.window_reference:
            x = x - x[:, : self.window_reference].mean(dim=1, keepdim=True)
        elif reference is not None:
            x = x - reference[:, None, :]
        if self.pool > 1:
            b, n, c = x.shape
            x = x.reshape(b, n // self.pool, self.pool, c).mean(dim=2)
        if self.force_change_channel:
            x = torch.cat([x, torch.linalg.vector_norm(x[..., :3], dim=-1, keepdim=True)], dim=-1)
        x = (x - self.norm_mean) / self.norm_std
        out, _ = self.lstm(x)
        return self.head(out[:, -1])


def probability_open(logits: torch.Tensor) -> torch.Tensor:
    """P(open) of the paper's Sigmoid output (its second unit)."""
    return torch.sigmoid(logits[:, 1])
