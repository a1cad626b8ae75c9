# gbt-features: HistGradientBoostingClassifier on 58 hand-made window features.
# Trained, like the default LSTM, to open from the pull onset on (target.pull); the
# threshold is tuned on the validation split in logit space with a margin (scoring
# the features of every training handover for cross-fitting would cost ~4 min more).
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
tuning: {early_tol: 250, premature_cost: 1000.0, premature_budget: 0.01, hold_grid: [1, 2, 3, 5, 8],
  impact_copies: 2, score_space: logit, margin: 0.5}
