"""The shared dueling double-DQN agent: networks, the epsilon-greedy safe policy, schedules."""
