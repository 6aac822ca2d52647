"""Error reduction for semantic SLAM trajectories (the paper's stacked LSTM and its baselines):
windows, networks, training, experiments, the architecture search and the shipped models."""
