"""Fixtures of the FMU tests: a small heterogeneous Terzaghi-like column and its exported FMUs."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from components.flow import FlowParams
from components.materials import PoroMaterial
from components.mechanics import Fixed, MechanicsParams, Roller, Traction
from components.mesh import rectangle
from coupler import CouplingSettings
from fmu.spec import ComponentSpec

#: time step [s]; the consolidation time H²/c_v of the column is ~50 s
DT = 2.0


@dataclass(frozen=True)
class Case:
    spec: ComponentSpec
    coupling: CouplingSettings


def small_case(nx: int = 6, ny: int = 12) -> Case:
    """Loaded, top-drained column [0, 0.5] × [0, 1] with log-normal permeability and varying α.

    91 nodes and 144 cells by default: 2D (so the fixed-stress split needs several iterations)
    and heterogeneous (so FMU start values and cell fields are not uniform).
    """
    d = rectangle(0.5, 1.0, 1.0 / ny, nx=nx, ny=ny)
    rng = np.random.default_rng(20240607)
    n = d.n_cells
    mat = PoroMaterial(E=np.full(n, 1e8), nu=np.full(n, 0.25), alpha=rng.uniform(0.8, 1.0, n),
                       biot_modulus=np.full(n, 2e9), permeability=1e-13 * np.exp(rng.normal(0.0, 0.5, n)),
                       viscosity=1e-3)
    mech = MechanicsParams(boundary_conditions=(
        Fixed(boundary="bottom"), Roller(boundary="left"), Roller(boundary="right"),
        Traction(boundary="top", traction=(0.0, -1e5))))
    spec = ComponentSpec(domain=d, material=mat, mechanics=mech, flow=FlowParams(drained=("top",)),
                         metadata={"scene": "fmu-test-column"})
    return Case(spec=spec, coupling=CouplingSettings(rel_tol=1e-10))


@pytest.fixture(scope="session")
def case() -> Case:
    return small_case()


@pytest.fixture(scope="session")
def exported(case, tmp_path_factory):
    """{fmi_version: SystemExport} — both FMUs and the SSP, built once per session."""
    pytest.importorskip("pythonfmu")
    pytest.importorskip("pythonfmu3")
    pytest.importorskip("fmpy")
    from fmu.export import export_all

    out = {}
    for version in (2, 3):
        out[version] = export_all(case.spec, tmp_path_factory.mktemp(f"fmi{version}"), version,
                                  coupling=case.coupling)
    return out
