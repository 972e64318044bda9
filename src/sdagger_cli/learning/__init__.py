"""The learner: the multi-task network, policies, training, checkpoints and evaluation."""
