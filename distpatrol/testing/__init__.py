"""Test support shipped with the package: small environments and naive reference computations."""
