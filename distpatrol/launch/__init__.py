"""Composition root: builds environments and roles from a config."""
