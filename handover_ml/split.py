"""Split stage: an episode store → a training store and a held-out store.

    train, test = split_store(store, test_fraction=0.2, seed=0, cut_disturbances=True)

Handovers are split by episode (never by window), stratified by kind and seeded.
Disturbance recordings are few (the shared set has one, with a handful of impacts) and they
are the only source of recorded impacts, which training cuts out and adds to its
windows. Held out whole, a lone recording would leave training without impacts; kept
whole in training, the impacts an evaluation injects would be impacts the detector
was trained on. With `cut_disturbances` each disturbance recording is cut in two
between its middle impacts (`cut_disturbance`): the first part trains, the second is
held out, so the held-out store's impacts and its false-release count are unseen.
"""

from __future__ import annotations

from handover_ml.augment import ImpactConfig, find_impacts
from handover_ml.store import Episode, EpisodeStore, build_store
from handover_ml.windowing import train_val_split


def cut_disturbance(ep: Episode, cfg: ImpactConfig) -> tuple[Episode, Episode] | None:
    """The recording cut halfway between its two middle impacts; None with fewer than 2.

    The parts are episodes `<id>#a` and `<id>#b`; the first holds ⌊k/2⌋ of its k
    impacts (`find_impacts` with `cfg`).
    """
    imps = find_impacts(ep.wrench, cfg)
    if len(imps) < 2:
        return None
    k = len(imps) // 2
    cut = (imps[k - 1].start + imps[k - 1].length + imps[k].start) // 2
    parts = []
    for tag, (a, b) in zip("ab", ((0, cut), (cut, ep.n_samples)), strict=True):
        joints = None if ep.joint_velocity is None else ep.joint_velocity[a:b]
        parts.append(
            Episode(
                episode_id=f"{ep.episode_id}#{tag}",
                source=ep.source,
                kind=ep.kind,
                wrench=ep.wrench[a:b],
                rate_hz=ep.rate_hz,
                input_rate_hz=ep.input_rate_hz,
                release_index=None,
                object=ep.object,
                joint_velocity=joints,
                extra=dict(ep.extra),
            )
        )
    return parts[0], parts[1]


def share_disturbances(
    store: EpisodeStore, cfg: ImpactConfig
) -> tuple[list[Episode], list[Episode]]:
    """Every disturbance episode of `store` cut in two (`cut_disturbance`): the first
    parts, and the second parts; an episode with too few impacts to share is a first
    part whole (it trains)."""
    first: list[Episode] = []
    second: list[Episode] = []
    for i, kind in enumerate(store.episodes["kind"]):
        if kind == "handover":
            continue
        ep = store.episode(i)
        parts = cut_disturbance(ep, cfg)
        first.append(ep if parts is None else parts[0])
        if parts is not None:
            second.append(parts[1])
    return first, second


# Meta keys `build_store` computes itself; the others of a split store carry over.
_BUILT_META = (
    "schema_version",
    "producer",
    "version",
    "channels",
    "units",
    "rate_hz",
    "label_rule",
    "counts",
    "inputs",
)


def split_store(
    store: EpisodeStore,
    test_fraction: float,
    seed: int,
    cut_disturbances: bool = False,
    impacts: ImpactConfig | None = None,
) -> tuple[EpisodeStore, EpisodeStore]:
    """(training store, held-out store); see the module docstring."""
    ids = [str(e) for e in store.episodes["episode_id"]]
    kinds = [str(k) for k in store.episodes["kind"]]
    train_pos, test_pos = train_val_split(len(ids), test_fraction, seed, kinds=kinds)
    if not cut_disturbances:
        return store.select([ids[i] for i in train_pos]), store.select([ids[i] for i in test_pos])
    # The handovers of the plain split; the disturbance recordings are shared below.
    train_eps = [store.episode(int(i)) for i in train_pos if kinds[i] == "handover"]
    test_eps = [store.episode(int(i)) for i in test_pos if kinds[i] == "handover"]
    first, second = share_disturbances(store, impacts or ImpactConfig())
    producer = str(store.meta.get("producer", "split"))
    inputs = store.meta.get("inputs") or {}
    kept = {k: v for k, v in store.meta.items() if k not in _BUILT_META}
    train, test = (
        build_store(eps, store.label_rule, store.rate_hz, producer, inputs, kept)
        for eps in (train_eps + first, test_eps + second)
    )
    return train, test
