"""How the fleet chooses actions: learned Q-policies and planner baselines."""
