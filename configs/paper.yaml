# lstm-paper: the published network and hyper-parameters (paper Sec. V, Fig. 3).
# LSTM(6 → 512, 1 layer) on the raw 500×6 window, last step → Linear 512→256 → ReLU →
# Linear 256→2 → Sigmoid; BCE on one-hot targets; Adam 4e-3 (the published config
# file says 1e-3); batch 256; early stopping with patience 50 on the training loss;
# P(open) > 0.9 opens, decided at every reading. GPU-sized: it trains correctly on a
# CPU, not fast (one window costs ~85 ms on one core; see docs/detectors.md).
detector: lstm
name: lstm-paper
window: {sequence_length: 500, stride: 10}
decision_period: 1
baseline_readings: 50
val_fraction: 0.15
balance: [weighted_loss, oversampling, undersampling]
lstm: {hidden_size: 512, num_layers: 1, head_size: 256, pool: 1, reference: none}
optim:
  learning_rate: 0.004
  batch_size: 256
  max_epochs: 1000
  patience: 50
  monitor: train_loss
augment: {impacts: true}
tuning: {early_tol: 250, premature_cost: 1000.0}
published_threshold: 0.9
use_threshold: tuned
torch_threads: null
