# Pipeline with the published hyper-parameters (paper Sec. V). Same layout as
# configs/cpu.yaml. Its LSTM trains correctly on the CPU, slowly (`--device cuda` puts it
# on a GPU where there is one).
# lstm-paper: the published network and hyper-parameters (paper Sec. V, Fig. 3).
# LSTM(6 → 512, 1 layer) on the raw 500×6 window, last step → Linear 512→256 → ReLU →
# Linear 256→2 → Sigmoid; BCE on one-hot targets; Adam 4e-3 (the published config
# file says 1e-3); batch 256; early stopping with patience 50 on the training loss;
# decided at every reading; the threshold is tuned on the validation split (the
# published P(open) > 0.9 is kept as the reference). One window costs ~100 ms of CPU
# (docs/notes/detector-cost.md): it cannot decide at 500 Hz on a CPU.

# Seeds the training split, sampling and augmentation of every detector.
seed: 0

data:
  real: ../shared/datasets/blind_handover  # the published CSV layout, or any ingest source
  test_fraction: 0.2                       # real episodes held out from training, per kind
  split_seed: 0

simulate: {episodes: 300, seed: 1, workers: 2}

# sim_generator.config.SimConfig (configs/sim.yaml documents every key); {} = defaults.
sim: {}

# handover_ml.config.IngestConfig; {} = defaults (500 Hz, 20 ms gaps, open_len 100).
ingest: {}

# lstm-paper (handover_ml.train.TrainConfig); its window is the pipeline's window.
train: &train
  detector: lstm
  name: lstm-paper
  window: {sequence_length: 500, stride: 10}
  decision_period: 1
  baseline_readings: 50
  val_fraction: 0.15
  balance: [weighted_loss, oversampling, undersampling]
  lstm: {hidden_size: 512, num_layers: 1, head_size: 256, pool: 1, reference: none}
  optim: {learning_rate: 0.004, batch_size: 256, max_epochs: 1000, patience: 50, monitor: train_loss}
  augment: {impacts: true}
  tuning: {early_tol: 250, premature_cost: 1000.0}
  published_threshold: 0.9
  use_threshold: tuned
  torch_threads: null


# The closed loop's detector, trained on the simulated episodes: the same network.
train_sim:
  <<: *train

eval: {seed: 0, early_tol: 250}

# controller.config.ControllerConfig (configs/controller.yaml documents every key).
controller: {}
# handover_closed_loop.config.ReplayConfig: scoring of closed-loop episodes.
replay: {}
# Closed-loop runs: episodes per controller/detector pair, all with impacts.
closed_loop: {episodes: 60, seed: 0}
