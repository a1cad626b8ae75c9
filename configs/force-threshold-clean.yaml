# force-threshold tuned on clean training handovers only (no impacts in the tuning
# set): the calibration a practitioner without disturbance recordings would get.
detector: force-threshold
name: force-threshold-clean
baseline_readings: 50
force: {baseline_readings: 50, hold_grid: [1, 5, 10, 25, 50, 75, 100, 150]}
augment: {impacts: false}
tuning: {early_tol: 250, premature_cost: 1000.0, premature_budget: 0.02}
