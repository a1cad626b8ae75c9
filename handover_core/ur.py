"""Names a UR arm goes by on every interface the project speaks."""

from __future__ import annotations

# The six joints (the store's qd1..qd6): UR ROS driver's names, in the order of the published
# joint_states_data.csv header (base to wrist).
UR_JOINT_NAMES: tuple[str, ...] = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
