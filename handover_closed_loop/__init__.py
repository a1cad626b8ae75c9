"""The closed loop: the handover controller against the simulated person, with a detector.

The one place that composes `controller`, `sim_generator` and a `handover_ml` detector;
`handover-ml replay` calls it (`handover_closed_loop.runner.replay_closed_loop`) and
`handover-ml sim-cell` runs its tick loop on the wire. One episode's set-up, tally and
outcome rule: `episode`; the tick loop of every cell and replay's command source: `loop`;
many episodes: `runner`; their summaries and files: `results`, `plots`; the `replay:`
config: `config`; seeded faults: `faults`; the ISO monitor: `iso_monitor` (its compiled
arithmetic: `iso_kernels`); protective stops: `stops`.
"""
