# The whole study: simulate → ingest → split → train → eval → replay → report.
# Every command is the one a user types; every parameter comes from params.yaml
# (`${...}` below, or the `--config params.yaml` section the command reads).
stages:
  simulate:
    cmd: >-
      handover-ml simulate --config params.yaml --episodes ${simulate.episodes}
      --seed ${simulate.seed} --workers ${simulate.workers} --out data/processed/sim
    deps: [sim_generator, handover_robot, handover_core]
    params: [sim, simulate]
    outs: [data/processed/sim]

  ingest:
    cmd: handover-ml ingest ${data.real} --config params.yaml --out data/processed/real
    deps: [handover_ml/ingest, "${data.real}"]
    params: [ingest, train.window]
    outs: [data/processed/real]

  split:
    cmd: >-
      handover-ml split data/processed/real --test-fraction ${data.test_fraction}
      --seed ${data.split_seed} --cut-disturbances --out-train data/processed/real_train
      --out-test data/processed/real_test
    deps: [data/processed/real, handover_ml/split.py]
    params: [data]
    outs: [data/processed/real_train, data/processed/real_test]

  train:
    cmd: >-
      handover-ml train --data data/processed/real_train --config params.yaml
      --section train --seed ${seed} --out models/lstm
    deps: &detector_code [data/processed/real_train, handover_ml/train, handover_ml/lstm.py,
                          handover_ml/detector.py, handover_ml/artifact.py,
                          handover_ml/augment.py, handover_ml/features.py,
                          handover_ml/thresholds.py, handover_ml/trees.py,
                          handover_ml/windowing.py, handover_ml/events.py,
                          handover_ml/device.py, handover_ml/streaming_lstm.py]
    params: [train, seed]
    outs: [models/lstm]

  train_gbt:
    cmd: >-
      handover-ml train --data data/processed/real_train
      --config configs/gbt.yaml --seed ${seed} --out models/gbt
    deps: *detector_code
    params:
      - seed
      - configs/gbt.yaml:
    outs: [models/gbt]

  train_force_threshold:
    cmd: >-
      handover-ml train --data data/processed/real_train
      --config configs/force-threshold.yaml --seed ${seed} --out models/force-threshold
    deps: *detector_code
    params:
      - seed
      - configs/force-threshold.yaml:
    outs: [models/force-threshold]

  # The closed loop replays the detector trained on the real recordings (the design's
  # "closed-loop episodes with the trained model") and, beside it, detectors trained on
  # simulated episodes (params.yaml's train_sim section: the same LSTM, a pull target
  # at 10 N, one member at its own decision rule); docs/notes/sim-to-real.md compares them.
  train_sim:
    cmd: >-
      handover-ml train --data data/processed/sim --config params.yaml
      --section train_sim --seed ${seed} --out models/lstm-sim
    deps: [data/processed/sim, handover_ml/train, handover_ml/lstm.py,
           handover_ml/detector.py, handover_ml/artifact.py, handover_ml/augment.py,
           handover_ml/features.py, handover_ml/thresholds.py, handover_ml/trees.py,
           handover_ml/windowing.py, handover_ml/events.py, handover_ml/device.py]
    params: [train_sim, seed]
    outs: [models/lstm-sim]

  train_force_threshold_sim:
    cmd: >-
      handover-ml train --data data/processed/sim
      --config configs/force-threshold.yaml --seed ${seed} --out models/force-threshold-sim
    deps: [data/processed/sim, handover_ml/train, handover_ml/thresholds.py,
           handover_ml/detector.py, handover_ml/artifact.py, handover_ml/augment.py]
    params:
      - seed
      - configs/force-threshold.yaml:
    outs: [models/force-threshold-sim]

  # The held-out split holds the part of the disturbance recording that training never
  # saw (`split --cut-disturbances`): its impacts are the ones injected here.
  eval:
    cmd: >-
      handover-ml eval --detector models/lstm --detector models/gbt
      --detector models/force-threshold --detector fz-threshold
      --data data/processed/real_test --inject-impacts data/processed/real_test
      --seed ${eval.seed} --early-tol ${eval.early_tol} --out results/eval_real
    deps: [models/lstm, models/gbt, models/force-threshold, data/processed/real_test,
           handover_ml/evaluate.py]
    params: [eval]
    metrics:
      - results/eval_real/metrics.json:
          cache: false
    outs: [results/eval_real/events.csv]
    plots:
      - results/eval_real/load_curves_clean.png:
          cache: false
      - results/eval_real/load_curves_impacts.png:
          cache: false
      - results/eval_real/confusion_matrices.png:
          cache: false
      - results/eval_real/latency_histogram.png:
          cache: false

  eval_sim:
    cmd: >-
      handover-ml eval --detector models/lstm --detector models/force-threshold
      --detector fz-threshold --data data/processed/sim --seed ${eval.seed}
      --early-tol ${eval.early_tol} --out results/eval_sim
    deps: [models/lstm, models/force-threshold, data/processed/sim, handover_ml/evaluate.py]
    params: [eval]
    metrics:
      - results/eval_sim/metrics.json:
          cache: false
    outs: [results/eval_sim/events.csv]
    plots:
      - results/eval_sim/load_curves_clean.png:
          cache: false

  replay:
    cmd: >-
      handover-ml replay --config params.yaml --sim-config params.yaml
      --controller compliant --detector models/lstm
      --controller compliant --detector models/lstm-sim
      --controller stiff --detector fz-threshold
      --controller stiff --detector models/force-threshold-sim
      --episodes ${closed_loop.episodes} --seed ${closed_loop.seed} --impacts
      --out results/replay
    deps: [models/lstm, models/lstm-sim, models/force-threshold-sim, handover_closed_loop, controller,
           handover_ml/open_loop.py,
           sim_generator, handover_robot, handover_core]
    params: [controller, replay, sim, closed_loop]
    outs: [results/replay/compliant-lstm/mcap, results/replay/compliant-lstm-sim/mcap,
           results/replay/stiff-fz-threshold/mcap, results/replay/stiff-force-threshold-sim/mcap]
    metrics:
      - results/replay/compliant-lstm/summary.json:
          cache: false
      - results/replay/compliant-lstm-sim/summary.json:
          cache: false
      - results/replay/stiff-fz-threshold/summary.json:
          cache: false
      - results/replay/stiff-force-threshold-sim/summary.json:
          cache: false
    plots:
      - results/replay/comparison.png:
          cache: false

  report:
    cmd: >-
      handover-ml report --out results/report.html --summary-md results/summary.md
      --store real=data/processed/real --store sim=data/processed/sim
      --train lstm=models/lstm --train gbt-features=models/gbt
      --train force-threshold=models/force-threshold
      --train lstm-sim=models/lstm-sim
      --eval real-held-out=results/eval_real --eval simulated=results/eval_sim
      --replay compliant+LSTM=results/replay/compliant-lstm
      --replay compliant+LSTM-sim=results/replay/compliant-lstm-sim
      --replay stiff+fz-threshold=results/replay/stiff-fz-threshold
      --replay stiff+force-threshold=results/replay/stiff-force-threshold-sim
    deps: [data/processed/real, data/processed/sim, models/lstm, models/gbt,
           models/force-threshold,
           models/lstm-sim, results/eval_real/metrics.json, results/eval_sim/metrics.json,
           results/replay/compliant-lstm/summary.json,
           results/replay/compliant-lstm-sim/summary.json,
           results/replay/stiff-fz-threshold/summary.json,
           results/replay/stiff-force-threshold-sim/summary.json, handover_ml/report.py]
    outs:
      - results/report.html:
          cache: false
      - results/summary.md:
          cache: false

# Plots of files inside stage outputs (`dvc plots show`).
plots:
  - models/lstm/training_curve.png
