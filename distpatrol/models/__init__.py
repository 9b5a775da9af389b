"""Estimators of the importance map from the samples taken so far."""
