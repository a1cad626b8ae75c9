"""The config of `control` (`handover_live.control`): its topics, the frame's settings,
the command interface, the frames of its inputs, its timeouts and the default tool."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from handover_live.node_frame import FrameConfig
from handover_live.ur import BASE_FRAME, WRENCH_FRAME, CommandInterface, ToolDescription, WireTopics


class ControlTopics(WireTopics):
    grasp: str | None = Field(None, description="std_msgs/Bool grasp signal (None: not used)")


class ControlConfig(FrameConfig):
    """Everything `control` needs besides the detector and the controller's config."""

    topics: ControlTopics = ControlTopics()
    command_interface: CommandInterface = "trajectory"
    base_frame: str = Field(BASE_FRAME, description="the frame of the hand pose and points")
    wrench_frame: str = Field(WRENCH_FRAME, description="the frame of the wrench (the flange)")
    detector_frame: Literal["recordings", "flange"] = Field(
        "recordings", description="the frame the detector was trained in (`store_frame`)"
    )
    tool: ToolDescription = ToolDescription()
    trajectory_horizon_s: float = Field(
        0.008, gt=0, description="the streamed trajectory's end, where it brings the arm to rest"
    )
    trajectory_hold_s: float = Field(
        0.004,
        gt=0,
        description="the streamed trajectory keeps the commanded velocities this long (a late "
        "answer finds the arm at speed), then ramps them to rest at the horizon",
    )
    joint_state_timeout_s: float = Field(
        0.01,
        gt=0,
        description="no joint state for this long after the last command: zero is commanded",
    )
    grasp_max_age_s: float = Field(
        0.05, gt=0, description="a grasp message older than this does not allow a release"
    )
    state_rate_hz: float = Field(
        50.0, gt=0, description="the state topic's rate (besides every change of phase)"
    )

    @model_validator(mode="after")
    def _hold_within_horizon(self) -> ControlConfig:
        if self.trajectory_hold_s >= self.trajectory_horizon_s:
            raise ValueError(
                f"trajectory_hold_s ({self.trajectory_hold_s}) must be shorter than "
                f"trajectory_horizon_s ({self.trajectory_horizon_s}): the streamed "
                "trajectory would not bring the arm to rest"
            )
        return self
