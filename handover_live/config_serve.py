"""The config of `serve` (`handover_live.serve`): its topics, the frame's settings, and
when its release logic (`handover_live.node.ReleaseNode`) stops trusting its input."""

from __future__ import annotations

from pydantic import Field

from handover_core.config import StrictModel
from handover_live.node_frame import FrameConfig, TopicSet


class ServeTopics(TopicSet):
    wrench: str = "/ft_sensor/wrench"
    start: str = "/handover/start"
    release: str = "/gripper/release"
    probability: str = "/handover/p_open"


class NodeConfig(StrictModel):
    """When the node stops trusting its input (the detector needs an unbroken stream)."""

    max_age_s: float = Field(0.01, gt=0, description="no reading for this long: stale input")
    max_stamp_gap_s: float = Field(
        0.01, gt=0, description="header stamps further apart than this: readings were lost"
    )
    rate_readings: int = Field(
        100, ge=2, description="readings after the start over which the stream's rate is checked"
    )
    rate_tolerance: float = Field(
        0.1, gt=0, lt=1, description="largest relative difference from the detector's rate"
    )


class ServeConfig(FrameConfig):
    """Everything `serve` needs besides the detector."""

    topics: ServeTopics = ServeTopics()
    queue_depth: int = Field(
        500, ge=1, description="readings the wrench subscription keeps (1 s at 500 Hz)"
    )
    node: NodeConfig = NodeConfig()
