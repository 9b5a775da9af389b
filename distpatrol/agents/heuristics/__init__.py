"""Planner baselines of the paper (§5.4) and the dataset wanderer: Greedy, VRP, Lawnmower and NRPP."""

from __future__ import annotations

from distpatrol.agents.heuristics.greedy import GreedyPlanner
from distpatrol.agents.heuristics.lawnmower import LawnmowerPlanner
from distpatrol.agents.heuristics.nrpp import NRPPlanner
from distpatrol.agents.heuristics.vrp import VRPPlanner
from distpatrol.core import Policy

#: Names accepted by make_planner.
PLANNERS = ("greedy", "vrp", "lawnmower", "nrpp")


def make_planner(name: str, env, *, seed: int = 0, vrp_time_limit_s: float = 2.0) -> Policy:
    """The planner `name` for the lakes of `env`; ValueError for an unknown name."""
    if name == "greedy":
        return GreedyPlanner()
    if name == "vrp":
        return VRPPlanner(env, time_limit_s=vrp_time_limit_s)
    if name == "lawnmower":
        return LawnmowerPlanner(env)
    if name == "nrpp":
        return NRPPlanner(env, seed=seed)
    raise ValueError(f"unknown planner {name!r}: choose one of {', '.join(PLANNERS)}")


__all__ = ["PLANNERS", "GreedyPlanner", "LawnmowerPlanner", "NRPPlanner", "VRPPlanner", "make_planner"]
