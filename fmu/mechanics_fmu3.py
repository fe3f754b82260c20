"""FMI 3 co-simulation FMU of the mechanics component (pythonfmu3), fields as Float64 arrays.

Same variables as :mod:`fmu.mechanics_fmu`, each field one array of length n_nodes or
n_cells (``pressure``, ``mean_total_stress``, ``displacement_x``, ...), plus the
``start_time`` parameter. The module stem ``mechanics_fmu3`` is unique among tdfrac FMUs.
"""

from __future__ import annotations

from pythonfmu3 import Fmi3Slave

from fmu._fmi3 import Fmi3FieldMixin


class TdfracMechanics3(Fmi3FieldMixin, Fmi3Slave):
    """tdfrac mechanics: plane-strain poroelasticity on a fixed mesh, fields as Float64 arrays."""

    _script_file = __file__
    component_kind = "mechanics"
