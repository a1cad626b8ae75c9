"""The LSTM module: referencing of its input."""

from __future__ import annotations

import pydantic
import pytest
import torch

from handover_ml.nets import LSTMConfig


def _model(reference: str) -> torch.nn.Module:
    torch.manual_seed(0)
    cfg = LSTMConfig(hidden_size=8, head_size=8, pool=5, reference=reference, reference_readings=5)
    return cfg.build(20).eval()


def test_window_start_reference_ignores_a_constant_offset() -> None:
    # A wrist offset that is constant over the window (bias, drift slower than 1 s)
    # cancels exactly; the episode-start model sees it.
    x = torch.randn(3, 20, 6, generator=torch.Generator().manual_seed(1))
    offset = torch.tensor([5.0, -3.0, 12.0, 0.5, -0.2, 0.1])
    win = _model("window_start")
    assert torch.allclose(win(x), win(x + offset), atol=1e-5)
    ep = _model("episode_start")
    assert not torch.allclose(ep(x), ep(x + offset), atol=1e-3)
    # ... unless the same offset is in its reference.
    ref = torch.zeros(3, 6)
    assert torch.allclose(ep(x, ref), ep(x + offset, ref + offset), atol=1e-5)


def test_window_start_reference_must_fit_the_window() -> None:
    cfg = LSTMConfig(reference="window_start", reference_readings=30)
    with pytest.raises(ValueError, match="reference_readings"):
        cfg.build(20)
    with pytest.raises(pydantic.ValidationError):
        LSTMConfig(reference="window_middle")
