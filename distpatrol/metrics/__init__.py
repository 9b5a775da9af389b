"""Prometheus metrics of the roles: a collector over each role's stats, served on 127.0.0.1."""
