# The default detector, lstm-cpu: what `handover-ml train` uses without --config.
# The same as the `train` section of configs/cpu.yaml (tests/handover_cli/test_cli.py
# checks), where every key is explained.
detector: lstm
name: lstm-cpu
window: {sequence_length: 500, stride: 10}
decision_period: 10
baseline_readings: 50
val_fraction: 0.15
balance: [weighted_loss, oversampling, undersampling]
lstm: {hidden_size: 64, num_layers: 1, head_size: 256, pool: 10, reference: episode_start}
optim: {learning_rate: 0.004, batch_size: 256, max_epochs: 20, patience: 50, monitor: train_loss,
  samples_per_epoch: 20480, lr_schedule: cosine}
target:
  pull: {level_n: 8.0, hold_readings: 5, lag_readings: 500, ref_readings: 50}
  pull_after_recorded_start: true
augment:
  impacts: true
  probability: 0.5
  scale_range: [0.5, 1.5]
  min_overlap: 25
  rotate: true
  stretch_range: [0.7, 1.5]
  synthetic: 200
  hold: {probability: 0.3, duration_s: [0.0, 1.5], keep_before_readings: 100}
  drift: {probability: 0.5}
published_threshold: 0.9
members: 3
use_threshold: fixed
fixed: {threshold: 0.9525741268, hold_decisions: 5}  # logit 3: scripts/crossval.py --sweep
torch_threads: 2
