"""Paired evaluation of fleet policies: the same episodes for every method, then statistics."""

from distpatrol.evaluation.policies import method_label, resolve_policy
from distpatrol.evaluation.runner import MethodLog, run_paired

__all__ = ["MethodLog", "method_label", "resolve_policy", "run_paired"]
