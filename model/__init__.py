"""Error reduction for semantic SLAM trajectories (stacked LSTM and baselines); see issue 4."""
