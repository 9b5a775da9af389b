"""distpatrol: distributed actor-learner training for lake-patrolling ASV fleets."""

__version__ = "0.1.0"
