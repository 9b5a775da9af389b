"""The actor role: environment workers acting with epsilon-greedy safe consensus."""
