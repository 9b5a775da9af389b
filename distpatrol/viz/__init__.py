"""Pictures: ground-truth fields, episodes, coverage heat maps."""
