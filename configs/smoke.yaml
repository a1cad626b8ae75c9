# Smoke pipeline: the layout of params.yaml (configs/cpu.yaml) at CI size — a few
# simulated episodes, a tiny LSTM trained for two short epochs (two members at the
# default's fixed decision rule, as the default's three), one closed-loop episode per
# controller. `tests/test_pipeline.py` runs it end to end through DVC.

seed: 0
data: {real: ../shared/datasets/blind_handover, test_fraction: 0.2, split_seed: 0}
simulate: {episodes: 6, seed: 1, workers: 1}
sim: {}
ingest: {}
train: &train
  detector: lstm
  name: lstm-smoke
  window: {sequence_length: 500, stride: 10}
  decision_period: 10
  lstm: {hidden_size: 16, num_layers: 1, head_size: 16, pool: 10, reference: episode_start}
  optim: {learning_rate: 0.004, batch_size: 64, max_epochs: 2, patience: 50, samples_per_epoch: 256,
    lr_schedule: cosine}
  target: {pull: {level_n: 8.0}, pull_after_recorded_start: true}
  augment: {impacts: true}
  members: 2
  use_threshold: fixed
  fixed: {threshold: 0.9525741268, hold_decisions: 5}
  torch_threads: 1
train_sim:
  <<: *train
  optim: {learning_rate: 0.004, batch_size: 64, max_epochs: 2, patience: 50, samples_per_epoch: 256}
  target: {pull: {level_n: 10.0, hold_readings: 10}, pull_after_recorded_start: true}
  members: 1
  fixed: {threshold: 0.5, hold_decisions: 3}
eval: {seed: 0, early_tol: 250}
controller: {}
replay: {plot_episodes: 1}
closed_loop: {episodes: 1, seed: 0}
