"""MuJoCo simulator of robot-to-human handovers."""
