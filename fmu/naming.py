"""How component variables are named and laid out in FMI.

One component variable becomes one or more *FMI fields*:

* a nodal or cell variable with one value per entry keeps its name (``pressure``,
  ``mean_total_stress``);
* a variable with several values per entry gets one field per column, suffixed
  ``_x``/``_y`` (``displacement_x``) or ``_xx``/``_yy``/``_xy`` (``strain_xx``);
* a global variable is one scalar (``well_pressure``).

In FMI 2 a field of size n is the block of Real scalars ``name[1]`` … ``name[n]`` (1-based,
mesh order); in FMI 3 it is one ``Float64`` array ``name`` of dimension n. This module is
pure Python: the FMU facades, the exporter, the SSP writer and the fmpy adapter all derive
their names from here, so they cannot drift apart.

Examples
--------
>>> from components.interface import Causality, Location, Variable
>>> v = Variable(name="displacement", causality=Causality.OUTPUT, location=Location.NODE,
...              unit="m", ncomp=2)
>>> [(f.name, f.size, f.component) for f in fmi_fields([v], n_nodes=4, n_cells=6)]
[('displacement_x', 4, 0), ('displacement_y', 4, 1)]
>>> fmi_fields([v], n_nodes=4, n_cells=6)[1].scalar_names()[:2]
['displacement_y[1]', 'displacement_y[2]']
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from components.interface import Causality, Location, Variable

__all__ = [
    "COMPONENT_SUFFIXES",
    "TUNABLE_PARAMETERS",
    "UNIT_EXPONENTS",
    "FmiField",
    "fmi_fields",
    "variability_of",
    "variable_from_dict",
    "variable_to_dict",
]

#: column suffixes of multi-component variables, by number of components
COMPONENT_SUFFIXES: Mapping[int, tuple[str, ...]] = {2: ("x", "y"), 3: ("xx", "yy", "xy")}

#: parameters a master changes between steps (FMI variability ``tunable``); every other
#: parameter (``initial_pressure``) is ``fixed``: it only counts before initialisation
TUNABLE_PARAMETERS = frozenset({"reference_mean_total_stress", "reference_mean_total_stress_vertices",
                                "stabilisation_scale"})


#: SI base-unit exponents of the units the components declare (FMI ``BaseUnit``)
UNIT_EXPONENTS: Mapping[str, Mapping[str, int]] = {
    "1": {},
    "Pa": {"kg": 1, "m": -1, "s": -2},
    "m": {"m": 1},
    "m^2": {"m": 2},
    "m/s": {"m": 1, "s": -1},
    "m^2/s": {"m": 2, "s": -1},
    "s": {"s": 1},
    "Pa s": {"kg": 1, "m": -1, "s": -1},
}


def variability_of(var: Variable) -> str:
    """FMI variability of a component variable: ``continuous``, ``tunable`` or ``fixed``.

    >>> from components.interface import Causality, Location, Variable
    >>> variability_of(Variable(name="initial_pressure", causality=Causality.PARAMETER,
    ...                         location=Location.NODE, unit="Pa"))
    'fixed'
    """
    if var.causality is not Causality.PARAMETER:
        return "continuous"
    return "tunable" if var.name in TUNABLE_PARAMETERS else "fixed"


@dataclass(frozen=True)
class FmiField:
    """One FMI field: a column of a component variable, on nodes, cells or global."""

    #: FMI base name, e.g. ``displacement_x``
    name: str
    #: component variable it belongs to, e.g. ``displacement``
    variable: str
    #: column of the variable (0 when the variable has one component)
    component: int
    #: number of components of the variable
    ncomp: int
    #: number of entries: n_nodes, n_cells, or 1 for a global scalar
    size: int
    #: ``input``, ``output`` or ``parameter``
    causality: str
    #: ``continuous``, ``tunable`` or ``fixed``
    variability: str
    unit: str
    description: str
    #: False for a global scalar (no ``[i]`` index, no array dimension)
    indexed: bool

    def scalar_names(self) -> list[str]:
        """FMI 2 scalar names of the field, 1-based."""
        if not self.indexed:
            return [self.name]
        return [f"{self.name}[{i}]" for i in range(1, self.size + 1)]

    def flat_index(self, entry: int) -> int:
        """Index of ``entry`` (0-based) in the variable's row-major flat buffer."""
        return entry * self.ncomp + self.component


def fmi_fields(variables: Iterable[Variable], n_nodes: int, n_cells: int) -> list[FmiField]:
    """FMI fields of a component's variables, in declaration order.

    Parameters
    ----------
    variables
        The component's :class:`~components.interface.Variable` declarations.
    n_nodes, n_cells
        Mesh size; fixes the length of nodal and cell fields.
    """
    out: list[FmiField] = []
    for var in variables:
        size = {Location.NODE: n_nodes, Location.CELL: n_cells, Location.GLOBAL: 1}[var.location]
        indexed = var.location is not Location.GLOBAL
        if var.ncomp == 1:
            suffixes: tuple[str, ...] = ("",)
        else:
            if var.name.endswith("_vertices"):  # one value per cell vertex (P2 σ̄ exchange), not a tensor
                cols = tuple(f"v{c + 1}" for c in range(var.ncomp))
            else:
                cols = COMPONENT_SUFFIXES.get(var.ncomp, tuple(str(c + 1) for c in range(var.ncomp)))
            suffixes = tuple(f"_{s}" for s in cols)
        for c, suffix in enumerate(suffixes):
            out.append(FmiField(
                name=f"{var.name}{suffix}", variable=var.name, component=c, ncomp=var.ncomp,
                size=size, causality=var.causality.value, variability=variability_of(var),
                unit=var.unit, description=var.description, indexed=indexed,
            ))
    return out


def variable_to_dict(var: Variable) -> dict[str, Any]:
    """JSON-ready form of a :class:`~components.interface.Variable`."""
    return {
        "name": var.name, "causality": var.causality.value, "location": var.location.value,
        "unit": var.unit, "description": var.description, "ncomp": var.ncomp,
        "lower": var.lower, "strict_lower": var.strict_lower,
    }


def variable_from_dict(d: Mapping[str, Any]) -> Variable:
    """Inverse of :func:`variable_to_dict`.

    >>> from components.interface import Causality, Location, Variable
    >>> v = Variable(name="p", causality=Causality.INPUT, location=Location.NODE, unit="Pa", lower=0.0)
    >>> variable_from_dict(variable_to_dict(v)) == v
    True
    """
    return Variable(
        name=d["name"], causality=Causality(d["causality"]), location=Location(d["location"]),
        unit=d["unit"], description=d.get("description", ""), ncomp=int(d.get("ncomp", 1)),
        lower=d.get("lower"), strict_lower=bool(d.get("strict_lower", False)),
    )
