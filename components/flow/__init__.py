"""Transient Darcy flow component with the fixed-stress source term."""

from .params import FlowParams
from .solver import FlowSolver, FlowSystem

__all__ = ["FlowParams", "FlowSolver", "FlowSystem"]
