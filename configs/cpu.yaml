# CPU default: the paper's LSTM family sized for a 2-core CPU (≤ 10 min on the
# 250 shared recordings). The input is pooled to 50 Hz inside the model (pool 10),
# and referenced to the episode's starting wrench; decisions every 10 readings (20 ms).
detector: lstm
name: lstm-cpu
window: {sequence_length: 500, stride: 10}
decision_period: 10
baseline_readings: 50
val_fraction: 0.15
balance: [weighted_loss, oversampling, undersampling]
lstm: {hidden_size: 64, num_layers: 1, head_size: 256, pool: 10, reference: episode_start}
optim:
  learning_rate: 0.004
  batch_size: 256
  max_epochs: 12
  patience: 50
  monitor: train_loss
  samples_per_epoch: 20480
augment:
  impacts: true
  probability: 0.5
  scale_range: [0.5, 1.5]
  min_overlap: 25
  rotate: true
  stretch_range: [0.7, 1.5]
  synthetic: 200
tuning: {early_tol: 250, premature_cost: 1000.0, hold_grid: [1, 2, 3, 5, 8], impact_copies: 2}
published_threshold: 0.9
use_threshold: tuned
torch_threads: 2
