"""Configuration: YAML sections as frozen dataclasses, strict loading, dotted overrides."""
