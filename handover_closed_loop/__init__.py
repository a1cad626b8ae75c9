"""The closed loop: the handover controller against the simulated person, with a detector.

The one place that composes `controller`, `sim_generator` and a `handover_ml` detector;
`handover-ml replay` calls it (`handover_closed_loop.runner.replay_closed_loop`). One
episode: `episode`; many: `runner`; their summaries and files: `results`, `plots`; the
`replay:` config: `config`; seeded faults: `faults`. `replay` re-exports them under the
former one-module name.
"""
