"""Coupling of the mechanics and flow components: splits, monolithic reference, API."""

from .acceleration import Aitken, Anderson, NoAcceleration
from .api import Simulation, make_coupler
from .fixed_stress import SplitCoupler
from .monolithic import MonolithicCoupler
from .schedule import WellSchedule
from .settings import CouplingDidNotConverge, CouplingSettings, IterationResidual, StepReport

__all__ = [
    "Aitken", "Anderson", "CouplingDidNotConverge", "CouplingSettings", "IterationResidual",
    "MonolithicCoupler", "NoAcceleration", "Simulation", "SplitCoupler", "StepReport",
    "WellSchedule", "make_coupler",
]
