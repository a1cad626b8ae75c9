# The default detector, lstm-cpu: what `handover-ml train` uses without --config.
# The same as the `train` section of configs/cpu.yaml (tests/handover_ml/test_train.py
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
augment:
  impacts: true
  probability: 0.5
  scale_range: [0.5, 1.5]
  min_overlap: 25
  rotate: true
  stretch_range: [0.7, 1.5]
  synthetic: 200
tuning:
  early_tol: 250
  premature_cost: 1000.0
  premature_budget: 0.01   # half the premature rate the evaluation accepts: the margin for a retrained model
  hold_grid: [1, 2, 3, 5, 8]
  impact_copies: 2
  cross_fit_folds: 3
  score_space: logit
  margin: 0.5
published_threshold: 0.9
use_threshold: tuned
torch_threads: 2
