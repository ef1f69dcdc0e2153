"""Training the models: windows of trajectories, the training loop, checkpoints and metrics."""
