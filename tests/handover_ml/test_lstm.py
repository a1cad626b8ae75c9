"""The LSTM module: referencing of its input."""

from __future__ import annotations

import pydantic
import pytest
import torch

from handover_ml.lstm import LSTMConfig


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


def test_force_change_channel_is_the_pooled_force_magnitude() -> None:
    torch.manual_seed(0)
    cfg = LSTMConfig(hidden_size=8, head_size=8, pool=5, force_change_channel=True)
    model = cfg.build(20).eval()
    assert model.lstm.input_size == 7 == cfg.input_size
    mean = torch.tensor([1.0, 2.0, 3.0, 0.1, 0.2, 0.3, 4.0])
    std = torch.tensor([2.0, 2.0, 2.0, 0.5, 0.5, 0.5, 3.0])
    model.set_normalization(mean, std)
    seen = {}
    model.lstm.register_forward_hook(lambda m, inp, out: seen.update(x=inp[0]))
    x = torch.zeros(1, 20, 6)
    x[0, 5:10, 0] = 3.0  # pooled step 1: force change (3, 4, 0) N
    x[0, 5:10, 1] = 4.0
    ref = torch.zeros(1, 6)
    model(x, ref)
    raw = seen["x"] * std + mean
    torch.testing.assert_close(raw[0, :, 6], torch.tensor([0.0, 5.0, 0.0, 0.0]))
    # The reference is taken off before the magnitude: a constant offset cancels.
    off = torch.tensor([[10.0, -7.0, 2.0, 0.0, 0.0, 0.0]])
    model(x + off[:, None, :], ref + off)
    torch.testing.assert_close(seen["x"] * std + mean, raw)
