"""Controller configs the closed-loop tests share."""

from __future__ import annotations

from controller.config import ControllerConfig
from handover_core.config import parse_config


def wrong_model_controller() -> ControllerConfig:
    """A controller configured wrong as a user could configure it: the arm stops ten
    times harder than it can (SSM with the paper's eq. 2 at 25 m/s² instead of 2.5), the
    tool's smallest face is 100 cm², no part of the person has a patch smaller than that
    (the hand's fingertip, 0.5 cm², left out), and the trunk is the pelvis (180 N instead
    of the chest's 140 N)."""
    parts = [p.model_dump() for p in ControllerConfig().safety.person_parts]
    for p in parts:
        p["contact_area_cm2"] = None
    trunk = next(p for p in parts if p["name"] == "trunk")
    trunk["body_region"] = "pelvis"
    wrong = {
        "stopping": "constant_decel",
        "max_decel_m_s2": 25.0,
        "tool_contact_area_cm2": 100.0,
        "person_parts": parts,
    }
    return parse_config(ControllerConfig, {"safety": wrong})
