"""`sim-cell`'s configuration: how the simulated cell speaks on the wire."""

from __future__ import annotations

from pydantic import Field

from handover_core.config import StrictModel
from handover_live.dds import MAX_DOMAIN_ID, QosName
from handover_live.ur import GRASP_TOPIC, CommandInterface, WireTopics


class CellTopics(WireTopics):
    grasp: str = GRASP_TOPIC
    clock: str = "/clock"


class SimCellConfig(StrictModel):
    """How the simulated cell speaks on the wire (besides `replay`'s episode config)."""

    topics: CellTopics = CellTopics()
    command_interface: CommandInterface = "trajectory"
    command_timeout_s: float | None = Field(
        None, gt=0, description="velocity interface: zero after this long without a command"
    )
    trajectory_cmd_timeout_s: float = Field(
        0.1, gt=0, description="the trajectory controller's cmd_timeout (from the trajectory's end)"
    )
    trajectory_kp_per_s: float = Field(
        20.0, ge=0, description="the trajectory controller's position gain"
    )
    lockstep: bool = False
    lockstep_timeout_s: float = Field(
        2.0, gt=0, description="lockstep: no answer within this: a missed tick"
    )
    grasp_signal: bool = False
    domain_id: int = Field(0, ge=0, le=MAX_DOMAIN_ID)
    qos: QosName = "reliable"
    wait_controller_s: float = Field(
        30.0, ge=0, description="how long to wait for a node on the command topic"
    )
