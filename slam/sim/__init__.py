"""The RGB-D simulator: worlds, trajectories, ray-cast rendering, odometry noise."""
