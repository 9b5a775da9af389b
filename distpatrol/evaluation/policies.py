"""Turn a method spec (random, a planner name, a checkpoint path) into a Policy for an env."""

from __future__ import annotations

from pathlib import Path

from distpatrol.agents.random_safe import RandomSafePolicy
from distpatrol.core import Policy
from distpatrol.errors import InputError
from distpatrol.pretrained import PREFIX, is_pretrained

#: Planner baselines of distpatrol.agents.heuristics.
PLANNERS = ("greedy", "vrp", "lawnmower", "nrpp")
#: Exploration of the "random" baseline: a random safe action with this probability, else keep heading.
RANDOM_EPSILON = 0.3
#: The specs resolve_policy accepts, for error messages.
ACCEPTED = f"'random', a planner ({', '.join(PLANNERS)}), pretrained:NAME, or an existing checkpoint file or run folder"


def spec_kind(spec: str) -> str:
    """'random', 'planner' or 'checkpoint' (a shipped one too); ValueError listing the accepted specs otherwise."""
    if spec == "random":
        return "random"
    if spec in PLANNERS:
        return "planner"
    if is_pretrained(spec) or (spec and Path(spec).exists()):
        return "checkpoint"
    raise InputError(f"unknown method {spec!r}: expected {ACCEPTED}")


def resolve_policy(spec: str, env, *, seed: int, vrp_time_limit_s: float) -> Policy:
    """The Policy a method spec names, built for `env` (greedy, epsilon 0, for learned policies)."""
    kind = spec_kind(spec)
    if kind == "random":
        return RandomSafePolicy(env.batch, env.n_agents, epsilon=RANDOM_EPSILON, seed=seed)
    if kind == "planner":
        try:
            from distpatrol.agents.heuristics import make_planner
        except ImportError as e:
            raise ImportError(f"planner {spec!r} needs distpatrol.agents.heuristics, which failed to import: {e}") from e
        return make_planner(spec, env, seed=seed, vrp_time_limit_s=vrp_time_limit_s)
    try:
        from distpatrol.agents.dqn.policy import QPolicy
    except ImportError as e:
        raise ImportError(f"checkpoint {spec!r} needs distpatrol.agents.dqn.policy, which failed to import: {e}") from e
    return QPolicy.from_checkpoint(spec, env, device="auto")


def method_label(spec: str, estimator: str) -> str:
    """Table label of a method spec with its importance estimator: 'greedy+myopic', 'drl:<run>+myopic'."""
    if spec_kind(spec) != "checkpoint":
        return f"{spec}+{estimator}"
    if is_pretrained(spec):
        return f"drl:{spec[len(PREFIX):]}+{estimator}"
    path = Path(spec)
    return f"drl:{path.stem if path.is_file() else path.name}+{estimator}"
