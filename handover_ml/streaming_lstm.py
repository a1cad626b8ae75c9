"""The LSTM's decisions computed as the readings come (`StreamingLSTM`): the same
weights as the batch path (`handover_ml.detector.LSTMScorer`), float32 numpy, a few
windows per reading."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from handover_ml.detector import LSTMScorer


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-x))


_ALL = 1 << 62  # "every window's reference is known"


def folded_weights(scorer: LSTMScorer) -> dict[str, Any]:
    """The LSTM members' weights for the streaming cell: stacked on a leading member
    axis, the gates reordered, the sigmoid gates halved for one tanh, the input
    normalization folded into the input weights and the bias."""
    # Every array has a leading member axis (one row per model of an ensemble).
    sds = [
        {k: v.detach().cpu().numpy().astype(np.float32) for k, v in m.state_dict().items()}
        for m in scorer.models
    ]
    n = sds[0]["lstm.weight_hh_l0"].shape[1]
    # torch's gate order is (i, f, g, o); (i, f, o, g) puts the three sigmoids together.
    order = np.r_[0 : 2 * n, 3 * n : 4 * n, 2 * n : 3 * n]
    # σ(z) = (1 + tanh(z / 2)) / 2: with the sigmoid gates' weights halved, one tanh
    # over all four gates does the work of three exp-based sigmoids and a tanh.
    scale = np.r_[np.full(3 * n, 0.5), np.ones(n)].astype(np.float32)

    def stack(f) -> np.ndarray:
        return np.ascontiguousarray(np.stack([f(sd) for sd in sds]))

    # The input normalization (x − mean) / std folded into the input weights and the
    # bias (in float64, then rounded once): a step's input costs one small matmul.
    w_ih = stack(lambda sd: sd["lstm.weight_ih_l0"][order].T * scale).astype(np.float64)
    mean = stack(lambda sd: sd["norm_mean"]).astype(np.float64)[:, :, None]
    std = stack(lambda sd: sd["norm_std"]).astype(np.float64)[:, :, None]
    bias = stack(lambda sd: (sd["lstm.bias_ih_l0"] + sd["lstm.bias_hh_l0"])[order] * scale)
    w_in = w_ih / std
    w_in_6 = np.ascontiguousarray(w_in[:, :6], dtype=np.float32)  # (members, 6, 4n)
    w_mag = np.ascontiguousarray(w_in[:, 6:], dtype=np.float32)  # (members, 0|1, 4n)
    bias_folded = (bias - np.einsum("kig,ki->kg", w_ih, mean[..., 0] / std[..., 0]))[
        :, None, :
    ].astype(np.float32)
    w_hh_t = stack(lambda sd: sd["lstm.weight_hh_l0"][order].T * scale)
    head = (
        stack(lambda sd: sd["head.0.weight"]),
        stack(lambda sd: sd["head.0.bias"]),
        stack(lambda sd: sd["head.2.weight"][1]),  # the "open" logit's row
        stack(lambda sd: sd["head.2.bias"][1]),
    )
    return {
        "w_in": w_in_6,
        "w_mag": w_mag,
        "bias": bias_folded,
        "w_hh_t": w_hh_t,
        "head": head,
        "hidden": n,
        "members": len(sds),
    }


class StreamingLSTM:
    """The LSTM's decisions computed as the readings come, a few windows per reading.

    When the decision period equals the pooling, consecutive windows are the same
    pooled steps shifted by one. Every window still starts from a zero state (that is
    the trained model), but the `steps` windows that contain a pooled step all need
    their cell step on it, and they have until the next pooled step (`pool` readings)
    to take it. So each reading takes one batched cell step for at most `chunk` of
    them, oldest window first: at a decision reading the oldest window is the one
    decided, its last step is the first one taken, and only the head is left. The
    work of a period is spread over its readings instead of falling on the decision
    reading (`scripts/bench_detector.py`, three members: p99 per reading ~100 µs, 2.5×
    lower than with one batched step of all windows there), and no reading pays a
    whole window (`steps` sequential cell steps, ~0.5-0.8 ms through torch).

    A window's first step needs its input reference: the episode's baseline (known
    after `baseline_readings`), or the mean of the window's own first readings
    (`window_start`). Pooled steps wait until the references of the windows that
    start there are known; a decision whose window is then not up to date runs its
    remaining steps alone. Same weights, float32 numpy instead of torch's fused LSTM:
    scores agree with the batch path within 1e-6 (tests/handover_ml/test_detector.py).
    """

    def __init__(self, scorer: LSTMScorer, min_readings: int, baseline_readings: int) -> None:
        w = folded_weights(scorer)
        self.w_in, self.w_mag, self.bias, self.w_hh_t, self.head = (
            w["w_in"],
            w["w_mag"],
            w["bias"],
            w["w_hh_t"],
            w["head"],
        )
        n, k = w["hidden"], w["members"]
        self.offsets = scorer.offsets
        self.single = k == 1 and not self.offsets[0]
        self.hidden = n
        self.pool = scorer.model.pool
        self.history = scorer.history
        self.steps = self.history // self.pool
        # Windows per reading: a pooled step's windows within the pool's readings but
        # the last, with room left to catch up after the windows waited for a reference.
        self.chunk = -(-self.steps // max(self.pool - 1, 1))
        self.window_reference = scorer.model.window_reference
        self.force_change = scorer.model.force_change_channel
        self.use_baseline = scorer.use_reference and not self.window_reference
        self.baseline_readings = baseline_readings
        # The first window starts at reading min_readings - history; pooled step p covers
        # readings offset + p·pool ... offset + p·pool + pool - 1 (windows are whole steps).
        first_start = min_readings - self.history
        self.offset = first_start % self.pool
        self.first_step = first_start // self.pool
        ring = 2 * self.steps + 1  # steps wait at most `steps` pooled steps for a reference
        self._pooled = np.zeros((ring, 6), dtype=np.float32)
        self._refs = np.zeros((ring, 6), dtype=np.float32)
        # Row r holds the window starting at pooled step `_row_start[r]` (≡ r mod steps),
        # which has taken its steps up to `_row_step[r]`.
        self._h = np.zeros((k, self.steps, n), dtype=np.float32)
        self._c = np.zeros((k, self.steps, n), dtype=np.float32)
        self._row_ref = np.zeros((self.steps, 6), dtype=np.float32)
        self._row_start = np.zeros(self.steps, dtype=np.int64)
        self._row_step = np.zeros(self.steps, dtype=np.int64)
        self.reset()

    def reset(self) -> None:
        self._h[:] = 0.0
        self._c[:] = 0.0
        self._row_start[:] = -_ALL
        self._row_step[:] = -_ALL
        self._avail = self.first_step - 1  # last pooled step whose input is in
        self._done = self.first_step - 1  # last pooled step every live window has taken
        self._next = 0  # windows (oldest first) that have taken step _done + 1
        self._ref_known = self.first_step - 1  # last window start whose reference is known
        self._proj_step = -_ALL  # the pooled step `_proj_xw` was computed on

    def _cell(self, h: np.ndarray, c: np.ndarray, xw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One LSTM step of every (member, row) of (h, c) on its projected input (`_proj`)."""
        n = self.hidden
        g = np.matmul(h, self.w_hh_t)
        g += xw
        np.tanh(g, out=g)
        i, f, o, cand = g[..., :n], g[..., n : 2 * n], g[..., 2 * n : 3 * n], g[..., 3 * n :]
        c = (f + 1.0) * c
        c += (i + 1.0) * cand
        c *= 0.5
        h = np.tanh(c)
        h *= o + 1.0
        h *= 0.5
        return h, c

    def _inputs(self, t: int, ref: np.ndarray) -> np.ndarray:
        """Gates input part (members, rows, 4·hidden): pooled step t minus `ref` (rows, 6)."""
        x = self._pooled[t % len(self._pooled)] - ref
        xw = np.matmul(x, self.w_in)
        if self.force_change:
            mag = np.sqrt(np.einsum("rc,rc->r", x[:, :3], x[:, :3]))
            xw += mag[:, None] * self.w_mag
        xw += self.bias
        return xw

    def _proj(self, t: int, ref: np.ndarray) -> np.ndarray:
        """`_inputs` for rows with references `ref`; once a step when all share one."""
        if not self.window_reference:
            if self._proj_step != t:
                self._proj_xw = self._inputs(t, ref[:1])
                self._proj_step = t
            return self._proj_xw
        return self._inputs(t, ref)

    def _work(self, budget: int) -> None:
        """Up to `budget` windows take their pending pooled step, oldest step and window first."""
        calls = 0
        while budget > 0 and calls < 2 and self._done < min(self._avail, self._ref_known):
            s = self._done + 1
            lo = max(self.first_step, s - self.steps + 1)  # the oldest window with step s
            count = s - lo + 1
            a = self._next
            b = min(count, a + budget)
            if b == count:  # the window starting at s begins in its row
                row = s % self.steps
                self._h[:, row] = 0.0
                self._c[:, row] = 0.0
                self._row_ref[row] = self._refs[s % len(self._refs)]
                self._row_start[row] = s
            r0 = (lo + a) % self.steps
            rows: slice | np.ndarray = (
                slice(r0, r0 + b - a)
                if r0 + b - a <= self.steps
                else np.arange(r0, r0 + b - a) % self.steps
            )
            xw = self._proj(s, self._row_ref[rows])
            self._h[:, rows], self._c[:, rows] = self._cell(self._h[:, rows], self._c[:, rows], xw)
            self._row_step[rows] = s
            calls += 1
            budget -= b - a
            if b == count:
                self._done, self._next = s, 0
            else:
                self._next = b

    def push(self, n: int, buf: np.ndarray, i: int, baseline: np.ndarray) -> None:
        """Reading n is in the ring buffer `buf` at i (and i + history)."""
        h, pool, ring = self.history, self.pool, len(self._pooled)
        last = buf[i + 1 : i + 1 + h]  # the last `history` readings, oldest first
        # t: the pooled step reading n completes (-1: none).
        t = (
            (n - self.offset) // pool
            if n >= self.offset and (n - self.offset) % pool == pool - 1
            else -1
        )
        if t >= 0:
            # Step t's input takes the slot of step t - ring: that one must be taken.
            while t - ring > self._done < min(self._avail, self._ref_known):
                self._work(self.steps)
            self._pooled[t % ring] = last[h - pool :].mean(axis=0, dtype=np.float32)
            self._avail = t
        # References of the windows starting at pooled steps up to r, once known.
        if self.window_reference:
            w = self.window_reference
            if n >= self.offset + w - 1 and (n - self.offset - w + 1) % pool == 0:
                r = (n - self.offset - w + 1) // pool
                if r >= self.first_step:
                    self._refs[r % ring] = last[h - w :].mean(axis=0, dtype=np.float32)
                    self._ref_known = r
        elif self._ref_known < _ALL and (not self.use_baseline or n + 1 >= self.baseline_readings):
            self._refs[:] = baseline.astype(np.float32) if self.use_baseline else 0.0
            self._ref_known = _ALL
        self._work(self.chunk)

    def decide(self, n: int) -> float:
        """Score of the window ending at reading n (a decision reading)."""
        t_end = (n - self.offset) // self.pool
        start = t_end - self.steps + 1
        row = start % self.steps
        taken = self._row_step[row] if self._row_start[row] == start else start - 1
        if taken >= t_end:
            hv = self._h[:, row]
        else:  # the window's steps not yet taken, on it alone (its reference is known)
            if taken >= start:
                hv, cv = self._h[:, row : row + 1], self._c[:, row : row + 1]
            else:
                hv = cv = np.zeros((len(self._h), 1, self.hidden), dtype=np.float32)
            ref = self._refs[start % len(self._refs)]
            for t in range(max(taken + 1, start), t_end + 1):
                hv, cv = self._cell(hv, cv, self._proj(t, ref[None]))
            hv = hv[:, 0]
        w1, b1, w2, b2 = self.head
        a = np.maximum(np.matmul(w1, hv[..., None])[..., 0] + b1, 0.0)
        z = np.einsum("kh,kh->k", a, w2) + b2
        if self.single:
            return float(_sigmoid(np.float64(z[0])))
        return float(_sigmoid(np.mean(z.astype(np.float64) - self.offsets)))
