"""Fault and attack scenarios run against the real roles, each printing its figures."""
