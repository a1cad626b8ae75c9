# gbt-features: HistGradientBoostingClassifier on 58 hand-made window features.
# Trained, like the default LSTM, to open from the pull onset on (target.pull), on every
# training handover; its decision rule (P(open) > 0.9975, logit 6, for 5 decisions) is
# the one `scripts/crossval.py --sweep` picks on held-out folds, as for the LSTM.
detector: gbt-features
name: gbt-features
window: {sequence_length: 500, stride: 10}
decision_period: 10
baseline_readings: 50
features: {spans: [25, 100, 250], levels_n: [2.0, 5.0, 10.0]}
gbt: {max_iter: 300, learning_rate: 0.1, max_leaf_nodes: 31, augmented_windows: 20000}
augment: {impacts: true, probability: 0.5, scale_range: [0.5, 1.5], rotate: true, stretch_range: [0.7, 1.5], synthetic: 200}
target:
  pull: {level_n: 8.0, hold_readings: 5, lag_readings: 500, ref_readings: 50}
use_threshold: fixed
fixed: {threshold: 0.9975273768, hold_decisions: 5}  # logit 6
