"""The closed loop: the handover controller against the simulated person, with a detector.

The one place that composes `controller`, `sim_generator` and a `handover_ml` detector
(`handover_closed_loop.replay`); `handover-ml replay` calls it.
"""
