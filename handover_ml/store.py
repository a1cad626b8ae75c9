"""The canonical episode store: the only format the pipeline reads after ingest.

A store is a folder with three files:

- ``samples.parquet``: one row per reading, episodes contiguous and in the order of
  ``episodes.parquet``: ``episode_id`` (string), ``sample`` (int, from 0), ``t``
  (seconds since the episode's first reading), ``fx fy fz`` (N), ``tx ty tz`` (N·m)
  as float32, ``label`` (int8) and ``qd1..qd6`` (rad/s, float32) where joint
  velocities exist (NaN for episodes without them).
- ``episodes.parquet``: one row per episode: ``episode_id``, ``source``, ``kind``
  (``handover``/``disturbance``), ``object``, ``n_samples``, ``release_index``
  (null for disturbances), ``rate_hz``, ``input_rate_hz``, plus any extra columns a
  producer adds (the simulator's ground-truth times, the object's mass).
- ``meta.json``: channels, units, rate, label rule, producer version, input fingerprints.

Writes are atomic: the store is built in a temporary sibling folder and renamed over
the destination, so a failed write leaves an existing store untouched.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import tempfile
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from handover_core.errors import StoreError
from handover_ml import __version__
from handover_ml.config import LabelRule
from handover_ml.events import label_window_start

log = logging.getLogger(__name__)

WRENCH_CHANNELS: tuple[str, ...] = ("fx", "fy", "fz", "tx", "ty", "tz")
JOINT_CHANNELS: tuple[str, ...] = ("qd1", "qd2", "qd3", "qd4", "qd5", "qd6")
UNITS: dict[str, str] = {
    "t": "s",
    **{c: "N" for c in WRENCH_CHANNELS[:3]},
    **{c: "N*m" for c in WRENCH_CHANNELS[3:]},
    **{c: "rad/s" for c in JOINT_CHANNELS},
}
EPISODE_COLUMNS: tuple[str, ...] = (
    "episode_id",
    "source",
    "kind",
    "object",
    "n_samples",
    "release_index",
    "rate_hz",
    "input_rate_hz",
)
SAMPLES_FILE = "samples.parquet"
EPISODES_FILE = "episodes.parquet"
META_FILE = "meta.json"
SCHEMA_VERSION = 1

Kind = Literal["handover", "disturbance"]


@dataclass(frozen=True)
class Episode:
    """One episode on the store's uniform grid (reading i is at t = i / rate_hz)."""

    episode_id: str
    source: str
    kind: Kind
    wrench: np.ndarray  # (n, 6) float32, fx fy fz [N], tx ty tz [N·m]
    rate_hz: float
    input_rate_hz: float
    release_index: int | None  # last reading before the gripper opened; None: disturbance
    object: str | None = None
    joint_velocity: np.ndarray | None = None  # (n, 6) float32 rad/s
    extra: dict[str, Any] = field(default_factory=dict)  # producer-specific columns

    @property
    def n_samples(self) -> int:
        return int(self.wrench.shape[0])


def episode_labels(n_samples: int, release_index: int | None, rule: LabelRule) -> np.ndarray:
    """Per-reading labels under the published rule (see `LabelRule`)."""
    labels = np.zeros(n_samples, dtype=np.int8)
    if release_index is not None:
        start = max(0, label_window_start(release_index, rule.open_len))
        labels[start : release_index + 1] = 1
    return labels


def file_fingerprint(path: Path) -> str:
    """sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@dataclass(frozen=True)
class EpisodeStore:
    """A loaded store: columnar samples, the episode table and the metadata."""

    samples: pd.DataFrame
    episodes: pd.DataFrame
    meta: dict[str, Any]

    @property
    def offsets(self) -> np.ndarray:
        """Row of each episode's first reading in `samples` (len = episodes + 1)."""
        n = self.episodes["n_samples"].to_numpy(dtype=np.int64)
        return np.concatenate([[0], np.cumsum(n)])

    @property
    def rate_hz(self) -> float:
        return float(self.meta["rate_hz"])

    @property
    def label_rule(self) -> LabelRule:
        """The rule the labels were made with (meta also records the rule's name)."""
        raw = {k: v for k, v in self.meta["label_rule"].items() if k != "name"}
        return LabelRule.model_validate(raw)

    def wrench(self) -> np.ndarray:
        """All readings as one (N, 6) float32 array (no copy when already contiguous)."""
        return np.ascontiguousarray(self.samples[list(WRENCH_CHANNELS)].to_numpy(np.float32))

    def labels(self) -> np.ndarray:
        return self.samples["label"].to_numpy(np.int8)

    def has_joints(self) -> bool:
        return all(c in self.samples.columns for c in JOINT_CHANNELS)

    def fingerprint(self) -> str:
        """Content hash of the store's episode table and metadata-relevant samples."""
        h = hashlib.sha256()
        h.update(self.episodes[["episode_id", "n_samples"]].to_csv(index=False).encode())
        h.update(self.wrench().tobytes())
        h.update(self.labels().tobytes())
        return h.hexdigest()

    def episode(self, i: int) -> Episode:
        """Episode at position `i` of the episode table."""
        row = self.episodes.iloc[i]
        lo, hi = self.offsets[i], self.offsets[i + 1]
        block = self.samples.iloc[lo:hi]
        joints = None
        if self.has_joints():
            j = block[list(JOINT_CHANNELS)].to_numpy(np.float32)
            joints = None if np.isnan(j).all() else j
        release = row["release_index"]
        extra = {c: row[c] for c in self.episodes.columns if c not in EPISODE_COLUMNS}
        return Episode(
            episode_id=str(row["episode_id"]),
            source=str(row["source"]),
            kind=row["kind"],
            wrench=block[list(WRENCH_CHANNELS)].to_numpy(np.float32),
            rate_hz=float(row["rate_hz"]),
            input_rate_hz=float(row["input_rate_hz"]),
            release_index=None if pd.isna(release) else int(release),
            object=None if pd.isna(row["object"]) else str(row["object"]),
            joint_velocity=joints,
            extra=extra,
        )

    def select(self, episode_ids: Iterable[str]) -> EpisodeStore:
        """A store holding only the given episodes, in the given order."""
        ids = list(episode_ids)
        pos = {e: i for i, e in enumerate(self.episodes["episode_id"])}
        missing = [e for e in ids if e not in pos]
        if missing:
            raise StoreError(f"episodes not in store: {', '.join(missing[:5])}")
        idx = [pos[e] for e in ids]
        offs = self.offsets
        rows = np.concatenate([np.arange(offs[i], offs[i + 1]) for i in idx]) if idx else []
        return EpisodeStore(
            samples=self.samples.iloc[rows].reset_index(drop=True),
            episodes=self.episodes.iloc[idx].reset_index(drop=True),
            meta=self.meta,
        )


def _check_unique(ids: Sequence[str], what: str) -> None:
    dup = sorted(i for i, n in Counter(ids).items() if n > 1)
    if dup:
        raise StoreError(f"{what}: {', '.join(dup[:5])}")


def _counts(kinds: Sequence[str], readings: int, positive: int) -> dict[str, int]:
    """The `counts` block of meta.json."""
    return {
        "episodes": len(kinds),
        "handover": sum(k == "handover" for k in kinds),
        "disturbance": sum(k == "disturbance" for k in kinds),
        "readings": int(readings),
        "positive": int(positive),
    }


def _sample_columns(
    episodes: Sequence[Episode],
    ids: list[str],
    n: np.ndarray,
    rate_hz: float,
    rule: LabelRule,
    with_joints: bool,
) -> dict[str, Any]:
    """The samples table's columns: every episode's readings end to end, labelled."""
    total = int(n.sum())
    wrench = np.concatenate([e.wrench for e in episodes]).astype(np.float32, copy=False)
    sample = np.concatenate([np.arange(k, dtype=np.int64) for k in n])
    cols: dict[str, Any] = {
        # Codes, not 1.3 M repeated strings (those alone cost ~270 MB).
        "episode_id": pd.Categorical.from_codes(
            np.repeat(np.arange(len(ids), dtype=np.int32), n), categories=ids
        ),
        "sample": sample,
        "t": sample / rate_hz,
    }
    for j, c in enumerate(WRENCH_CHANNELS):
        cols[c] = wrench[:, j]
    cols["label"] = np.concatenate(
        [episode_labels(e.n_samples, e.release_index, rule) for e in episodes]
    )
    if with_joints:
        qd = np.full((total, 6), np.nan, dtype=np.float32)
        o = 0
        for e, k in zip(episodes, n, strict=True):
            if e.joint_velocity is not None:
                qd[o : o + k] = e.joint_velocity
            o += k
        for j, c in enumerate(JOINT_CHANNELS):
            cols[c] = qd[:, j]
    return cols


def _episode_table(episodes: Sequence[Episode], ids: list[str], n: np.ndarray) -> pd.DataFrame:
    """One row per episode: its source, kind, object, size, release and extra fields."""
    extra_keys: list[str] = []
    for e in episodes:
        extra_keys += [k for k in e.extra if k not in extra_keys]
    return pd.DataFrame(
        {
            "episode_id": ids,
            "source": [e.source for e in episodes],
            "kind": [e.kind for e in episodes],
            "object": [e.object for e in episodes],
            "n_samples": n,
            "release_index": pd.array([e.release_index for e in episodes], dtype="Int64"),
            "rate_hz": [float(e.rate_hz) for e in episodes],
            "input_rate_hz": [float(e.input_rate_hz) for e in episodes],
            **{k: [e.extra.get(k) for e in episodes] for k in extra_keys},
        }
    )


def build_store(
    episodes: Sequence[Episode],
    rule: LabelRule,
    rate_hz: float,
    producer: str,
    inputs: dict[str, str] | None = None,
    extra_meta: dict[str, Any] | None = None,
) -> EpisodeStore:
    """Assemble episodes into a store, labelling every reading with `rule`."""
    if not episodes:
        raise StoreError("no episodes to store")
    ids = [e.episode_id for e in episodes]
    _check_unique(ids, "duplicate episode ids")
    for e in episodes:
        if not np.isclose(e.rate_hz, rate_hz):
            raise StoreError(f"{e.episode_id}: rate {e.rate_hz} Hz differs from {rate_hz} Hz")
    with_joints = any(e.joint_velocity is not None for e in episodes)
    n = np.array([e.n_samples for e in episodes], dtype=np.int64)
    total = int(n.sum())
    cols = _sample_columns(episodes, ids, n, rate_hz, rule, with_joints)
    samples = pd.DataFrame(cols)
    table = _episode_table(episodes, ids, n)
    meta = {
        "schema_version": SCHEMA_VERSION,
        "producer": producer,
        "version": __version__,
        "channels": list(WRENCH_CHANNELS) + (list(JOINT_CHANNELS) if with_joints else []),
        "units": {k: v for k, v in UNITS.items() if k in cols},
        "rate_hz": float(rate_hz),
        "label_rule": {"name": "last_open_len_before_release", **rule.model_dump()},
        "counts": _counts([e.kind for e in episodes], total, int(cols["label"].sum())),
        "inputs": dict(sorted((inputs or {}).items())),
        **(extra_meta or {}),
    }
    return EpisodeStore(samples=samples, episodes=table, meta=meta)


def write_store(store: EpisodeStore, out_dir: Path) -> Path:
    """Write `store` to `out_dir` atomically (temporary sibling folder, then rename)."""
    out_dir = Path(out_dir)
    parent = out_dir.parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.tmp-", dir=parent))
    try:
        pq.write_table(
            pa.Table.from_pandas(store.samples, preserve_index=False),
            tmp / SAMPLES_FILE,
            compression="zstd",
        )
        pq.write_table(
            pa.Table.from_pandas(store.episodes, preserve_index=False), tmp / EPISODES_FILE
        )
        (tmp / META_FILE).write_text(json.dumps(store.meta, indent=2, default=_json_default))
        backup = None
        if out_dir.exists():
            backup = parent / f".{out_dir.name}.old-{os.getpid()}"
            os.replace(out_dir, backup)
        os.replace(tmp, out_dir)
        if backup is not None:
            shutil.rmtree(backup, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out_dir


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def read_store(path: Path) -> EpisodeStore:
    """Load and check a store written by `write_store`."""
    path = Path(path)
    for name in (SAMPLES_FILE, EPISODES_FILE, META_FILE):
        if not (path / name).is_file():
            raise StoreError(f"{path}: not an episode store (missing {name})")
    try:
        meta = json.loads((path / META_FILE).read_text())
        samples = pq.read_table(path / SAMPLES_FILE).to_pandas()
        episodes = pq.read_table(path / EPISODES_FILE).to_pandas()
    except (OSError, ValueError, pa.ArrowException) as err:
        raise StoreError(f"{path}: unreadable store ({err})") from None
    missing = [c for c in EPISODE_COLUMNS if c not in episodes.columns]
    missing += [
        c
        for c in ("episode_id", "sample", "t", *WRENCH_CHANNELS, "label")
        if c not in samples.columns
    ]
    if missing:
        raise StoreError(f"{path}: store lacks columns {', '.join(missing)}")
    if int(episodes["n_samples"].sum()) != len(samples):
        raise StoreError(f"{path}: episode lengths do not add up to the sample count")
    episodes["release_index"] = episodes["release_index"].astype("Int64")
    return EpisodeStore(samples=samples, episodes=episodes, meta=meta)


def concat_stores(stores: Sequence[EpisodeStore], names: Sequence[str]) -> EpisodeStore:
    """One store holding every episode of `stores` (e.g. simulation shards), in order.

    The stores must share rate and label rule; episode ids must be unique across them.
    `names` (one per store, e.g. its folder) are recorded in the metadata.
    """
    if not stores:
        raise StoreError("nothing to merge")
    first = stores[0]
    for s, name in zip(stores[1:], names[1:], strict=True):
        for key in ("rate_hz", "label_rule"):
            if s.meta.get(key) != first.meta.get(key):
                raise StoreError(
                    f"{name}: {key} {s.meta.get(key)} differs from {names[0]}'s "
                    f"{first.meta.get(key)}"
                )
    ids = [str(e) for s in stores for e in s.episodes["episode_id"]]
    _check_unique(ids, "episode ids repeat across the stores")
    samples = pd.concat(
        [s.samples.assign(episode_id=s.samples["episode_id"].astype(str)) for s in stores],
        ignore_index=True,
    )
    samples["episode_id"] = pd.Categorical(samples["episode_id"], categories=ids)
    episodes = pd.concat([s.episodes for s in stores], ignore_index=True)
    episodes["release_index"] = episodes["release_index"].astype("Int64")
    labels = samples["label"].to_numpy()
    inputs: dict[str, str] = {}
    for s in stores:
        inputs.update(s.meta.get("inputs", {}))
    meta = {
        **{k: v for k, v in first.meta.items() if k not in ("inputs", "counts")},
        "producer": "handover-ml merge",
        "version": __version__,
        "merged_from": [
            {"store": n, "producer": s.meta.get("producer"), "episodes": len(s.episodes)}
            for s, n in zip(stores, names, strict=True)
        ],
        "counts": _counts(list(episodes["kind"]), len(samples), int(labels.sum())),
        "inputs": dict(sorted(inputs.items())),
    }
    if any(JOINT_CHANNELS[0] in s.samples.columns for s in stores):
        meta["channels"] = list(WRENCH_CHANNELS) + list(JOINT_CHANNELS)
    return EpisodeStore(samples=samples, episodes=episodes, meta=meta)
