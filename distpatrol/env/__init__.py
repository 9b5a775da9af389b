"""The vectorized patrolling environment (numpy only) and its PettingZoo adapter lake_patrol_v0."""

from distpatrol.env.observations import CHANNELS, build_observations
from distpatrol.types import StepState
from distpatrol.env.patrolling import StepOutput, VecPatrolEnv

__all__ = ["CHANNELS", "StepOutput", "StepState", "VecPatrolEnv", "build_observations"]
