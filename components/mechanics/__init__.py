"""Plane-strain poroelastic mechanics component."""

from .params import Fixed, MechanicsParams, RigidPlate, Roller, Traction
from .solver import MechanicsSolver, MechanicsSystem

__all__ = ["Fixed", "MechanicsParams", "MechanicsSolver", "MechanicsSystem", "RigidPlate", "Roller", "Traction"]
