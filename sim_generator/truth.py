"""The ground truth of one simulated episode: when each event happened, and in what order.

The world's parts write it as the events happen (`HandoverWorld.truth`): the person its
arrival, first contact, grasp, load taken, pull start and the ideal release, and each
phase it enters; the gripper its opening and the object's drop. The episode generator
stores the times (`episodes.parquet`, docs/simulator.md "Ground truth").
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class GroundTruth:
    """Event times (s) of one episode; None until (unless) they happen.

    `events` lists every event as (t_s, what) in the order it happened: the person's
    phases by name, ``gripper_open`` and ``dropped``.
    """

    arrival_s: float | None = None
    first_contact_s: float | None = None
    grasp_s: float | None = None
    load_taken_s: float | None = None
    pull_s: float | None = None
    release_ideal_s: float | None = None
    gripper_open_s: float | None = None
    dropped_s: float | None = None
    events: list[tuple[float, str]] = field(default_factory=list)

    def record(self, t_s: float, what: str) -> None:
        """Note that `what` happened at `t_s`."""
        self.events.append((t_s, what))
