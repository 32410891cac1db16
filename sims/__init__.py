"""Simulated cells for bothrow: the paper's projectile model and a rigid-body rim world."""

from sims.motion import ThrowMove
from sims.projectile import ProjectileCell, ProjectileConfig
from sims.rim import RimCell, RimConfig

__all__ = ["ProjectileCell", "ProjectileConfig", "RimCell", "RimConfig", "ThrowMove"]
