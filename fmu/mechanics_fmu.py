"""FMI 2 co-simulation FMU of the mechanics component (pythonfmu).

Exported by :func:`fmu.export.export_fmu`; the mesh, material and parameters come from
``resources/tdfrac_data/spec.npz``. Fields are indexed Real scalars, 1-based in mesh
order: inputs ``pressure[i]``, ``stiffness_factor[j]``, ``biot_alpha[j]``,
``undrained_stabilisation[j]``, ``volumetric_strain_iterate[j]``; outputs
``mean_total_stress[j]``, ``volumetric_strain[j]``, ``displacement_x[i]``,
``displacement_y[i]``, ``strain_xx[j]``, ``strain_yy[j]``, ``strain_xy[j]`` and one
``plate_displacement_<boundary>`` per rigid plate (i: nodes, j: cells).

The module stem ``mechanics_fmu`` is unique among tdfrac FMUs: pythonfmu imports the
facade by stem into the host interpreter, so two FMUs with one stem would collide.
"""

from __future__ import annotations

from typing import Any

from pythonfmu import Fmi2Slave

from fmu._fmi2 import Fmi2FieldMixin


class TdfracMechanics(Fmi2FieldMixin, Fmi2Slave):
    """Quasi-static plane-strain poroelastic mechanics (tdfrac) on a fixed mesh."""

    _script_file = __file__
    component_kind = "mechanics"
    description = "tdfrac mechanics: plane-strain poroelasticity, P1/P2 triangles, fields as indexed scalars"

    def __init__(self, **kwargs: Any) -> None:
        # Keep a method defined in this module: pythonfmu 0.7.0's native class lookup drops one
        # reference to the module's globals dict per instantiation when the slave class defines
        # no function here, which frees the dict and crashes the interpreter at the next GC.
        super().__init__(**kwargs)
