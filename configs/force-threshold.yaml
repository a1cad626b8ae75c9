# force-threshold: |F - F0| > tau for `hold` readings; tau and hold tuned on the
# training split (clean and with one training impact each).
detector: force-threshold
name: force-threshold
baseline_readings: 50
force: {baseline_readings: 50, hold_grid: [1, 5, 10, 25, 50, 75, 100, 150]}
tuning: {early_tol: 250, premature_cost: 1000.0, premature_budget: 0.02}
