"""ROI-ScoreNet and ScoreNet: networks, prediction, checkpoints, training."""
