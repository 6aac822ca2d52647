"""Error reduction for semantic SLAM trajectories (the paper's stacked LSTM and its baselines).

Its rooms, bottom up: windows (encodings, normaliser), networks, settings (TrainSettings, Trained),
calibration (the linear motion calibration), losses, gain, windowed and stream (the two forms),
checkpoint, training (one loop for both forms), correction (correcting a trajectory, a solution or a
run with a model), dataset, splits, baselines, realdata, experiment, search, shipped/."""
