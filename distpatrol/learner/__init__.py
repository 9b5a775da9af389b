"""The learner role: double-DQN updates, target network, versioned weights, checkpoints."""
