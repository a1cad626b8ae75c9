"""The LSTM release classifier (paper Sec. V, Fig. 3) and its CPU-sized variant.

Paper: an LSTM over the last 500 FT readings (input size 6, hidden 512, one layer), its
last time step through Linear 512→256, ReLU, Linear 256→2 and a Sigmoid; targets are
one-hot [do not open, open] with binary cross-entropy. The module returns the two
logits; `probability_open` applies the Sigmoid, and training uses
`BCEWithLogitsLoss`, which is the paper's Sigmoid + BCE computed stably.

The input is the raw window in N and N·m. Inside the module it is referenced
(optionally minus the episode's starting wrench, given as `reference`), normalized with
per-channel statistics fitted on the training split (stored as buffers, so they travel
with the weights) and, for the CPU variant, average-pooled in time (500 readings at
500 Hz → 50 steps at 50 Hz).
"""

from __future__ import annotations

from typing import Literal

import torch
from pydantic import Field
from torch import nn

from handover_ml.config import StrictModel

N_CHANNELS = 6


class LSTMConfig(StrictModel):
    """Shape of the LSTM classifier. Defaults: the CPU variant; paper: 512/256/pool 1."""

    hidden_size: int = Field(64, ge=1, description="LSTM hidden units (paper: 512)")
    num_layers: int = Field(1, ge=1, description="stacked LSTM layers (paper: 1)")
    head_size: int = Field(256, ge=1, description="hidden units of the head (paper: 256)")
    pool: int = Field(10, ge=1, description="readings averaged per LSTM step (paper: 1)")
    reference: Literal["none", "episode_start"] = Field(
        "episode_start",
        description="subtract the episode's starting wrench from the input (paper: none)",
    )

    def build(self, sequence_length: int) -> ReleaseLSTM:
        return ReleaseLSTM(
            self.hidden_size, self.num_layers, self.head_size, self.pool, sequence_length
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
    ) -> None:
        super().__init__()
        if sequence_length % pool:
            raise ValueError(f"sequence_length {sequence_length} is not a multiple of pool {pool}")
        self.pool = pool
        self.sequence_length = sequence_length
        self.register_buffer("norm_mean", torch.zeros(N_CHANNELS))
        self.register_buffer("norm_std", torch.ones(N_CHANNELS))
        self.lstm = nn.LSTM(N_CHANNELS, hidden_size, num_layers=num_layers, batch_first=True)
        self.head = nn.Sequential(
            nn.Linear(hidden_size, head_size), nn.ReLU(), nn.Linear(head_size, 2)
        )

    def set_normalization(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        self.norm_mean.copy_(mean)
        self.norm_std.copy_(std)

    def forward(self, window: torch.Tensor, reference: torch.Tensor | None = None) -> torch.Tensor:
        """`window` (B, L, 6) raw readings; `reference` (B, 6) subtracted first → logits (B, 2)."""
        x = window
        if reference is not None:
            x = x - reference[:, None, :]
        x = (x - self.norm_mean) / self.norm_std
        if self.pool > 1:
            b, n, c = x.shape
            x = x.reshape(b, n // self.pool, self.pool, c).mean(dim=2)
        out, _ = self.lstm(x)
        return self.head(out[:, -1])


def probability_open(logits: torch.Tensor) -> torch.Tensor:
    """P(open) of the paper's Sigmoid output (its second unit)."""
    return torch.sigmoid(logits[:, 1])
