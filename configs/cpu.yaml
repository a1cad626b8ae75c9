# The study's parameters: the single source of truth of `dvc repro` and `make demo`.
# Every stage reads its section (`--config params.yaml`) or gets a value through
# `${...}` in dvc.yaml. params.yaml links to this file (the CPU default);
# configs/paper.yaml and configs/smoke.yaml are the same layout with the published
# and the CI parameters: `ln -sf configs/paper.yaml params.yaml` switches.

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

# handover_ml.train.TrainConfig; its window is the pipeline's window.
# CPU default: the paper's LSTM family sized for a 2-core CPU (≤ 10 min on the
# 250 shared recordings). The input is pooled to 50 Hz inside the model (pool 10),
# and referenced to the episode's starting wrench; decisions every 10 readings (20 ms).
# It is trained to open from the pull onset on (target.pull; the store's label stays
# the published rule). Three members from different seeds, trained on every training
# handover, score by their mean logit; the decision rule (P(open) > 0.9526, logit 3,
# for 5 decisions) is the one cross-validation picks on held-out folds
# (docs/notes/decision-rules.md, docs/notes/lstm-variants.md: what each is worth).
train: &train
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
  # On a store that records each pull's start (`t_pull_s`, the simulator's) the onset is
  # searched from it on: an impact before the pull is not taken for its onset.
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
    # The recordings end at the key press: without held pulls (the person still pulling
    # after it, labelled open) a pull the detector missed at its start is never answered
    # in closed loop. Drift: the sensor offset's slow drift, so it is not taken for the
    # load moving to the hand (handover_ml.augment: HoldConfig, DriftConfig).
    hold: {probability: 0.3, duration_s: [0.0, 1.5], keep_before_readings: 100}
    drift: {probability: 0.5}
  published_threshold: 0.9
  members: 3
  use_threshold: fixed
  fixed: {threshold: 0.9525741268, hold_decisions: 5}  # logit 3: scripts/crossval.py --sweep
  torch_threads: 2

# The closed loop's detector, trained on the simulated episodes: the same LSTM with a
# pull target searched from each episode's recorded pull start (from the episode start,
# half the simulated handovers' impacts passed for the pull, and 86 of 250 recordings
# were released prematurely), 12 epochs at a constant rate, on every simulated episode.
# Its onset is 10 N held for 10 readings (train's 8 N for 5 gave the same on-time mean
# over three training seeds with 3 more premature releases, 12.0 against 9.0: on the
# recordings the key press comes later than 0.7 s after the 8 N onset in 13 of 250,
# after the 10 N onset in 7). Its rule is the classifier's own boundary, P(open) > 0.5,
# for 3 decisions (60 ms): a rule tuned on simulated validation episodes (P > 0.91-0.99
# for 1-5 decisions over three training seeds) kept 12 fewer recordings on time
# (docs/notes/sim-to-real.md).
train_sim:
  <<: *train
  optim: {learning_rate: 0.004, batch_size: 256, max_epochs: 12, patience: 50, monitor: train_loss,
    samples_per_epoch: 20480}
  # impacts only: the held pulls and the drift were measured for the real recordings
  augment: {impacts: true, probability: 0.5, scale_range: [0.5, 1.5], min_overlap: 25,
    rotate: true, stretch_range: [0.7, 1.5], synthetic: 200}
  target:
    pull: {level_n: 10.0, hold_readings: 10, lag_readings: 500, ref_readings: 50}
    pull_after_recorded_start: true
  members: 1
  fixed: {threshold: 0.5, hold_decisions: 3}


eval: {seed: 0, early_tol: 250}

# controller.config.ControllerConfig (configs/controller.yaml documents every key).
controller: {}
# handover_closed_loop.config.ReplayConfig: scoring of closed-loop episodes.
replay: {}
# Closed-loop runs: episodes per controller/detector pair, all with impacts (the
# closed loop runs near real time on 2 cores; the 60-handover comparison of the paper
# is `handover-ml replay ... --episodes 60`, see README).
closed_loop: {episodes: 6, seed: 0}
