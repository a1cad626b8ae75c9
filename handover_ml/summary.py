"""A short description of an episode store: what `handover-ml info` prints."""

from __future__ import annotations

from typing import Any

import numpy as np

from handover_ml.config import WindowConfig
from handover_ml.store import EpisodeStore
from handover_ml.windowing import build_window_index


def summarize_store(store: EpisodeStore, window: WindowConfig) -> dict[str, Any]:
    """Counts per kind and object, durations, labels and windows of `store`."""
    eps = store.episodes
    rate = store.rate_hz
    index = build_window_index(store.offsets, store.labels(), window)
    objects = eps["object"].fillna("unknown")
    per_object = {
        str(o): int(n) for o, n in objects[eps["kind"] == "handover"].value_counts().items()
    }
    dur = eps["n_samples"].to_numpy() / rate
    return {
        "episodes": len(eps),
        "handover": int((eps["kind"] == "handover").sum()),
        "disturbance": int((eps["kind"] == "disturbance").sum()),
        "objects": dict(sorted(per_object.items())),
        "readings": len(store.samples),
        "positive_readings": int(store.labels().sum()),
        "duration_s": {
            "total": round(float(dur.sum()), 1),
            "median": round(float(np.median(dur)), 2),
            "min": round(float(dur.min()), 2),
            "max": round(float(dur.max()), 2),
        },
        "rate_hz": rate,
        "label_rule": store.meta.get("label_rule"),
        "windows": {
            **window.model_dump(),
            "total": len(index),
            "positive": int(index.label.sum()),
        },
        "joint_velocities": int(
            sum(store.episode(i).joint_velocity is not None for i in range(len(eps)))
        )
        if store.has_joints()
        else 0,
    }
