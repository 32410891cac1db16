"""Simulated cells for bothrow: the paper's projectile model and a rigid-body rim world."""

from sims.motion import ThrowMove
from sims.projectile import ProjectileCell, ProjectileConfig

__all__ = ["ProjectileCell", "ProjectileConfig", "ThrowMove"]
