r"""Scene → mesh, material, component parameters and a ready :class:`coupler.Simulation`.

:func:`build_components` is the single place where a scene becomes the four objects every
backend needs (domain, material, mechanics and flow parameters); the in-process run and
the FMU export both start from it. Geometry is decided on cell centroids (regions) and
facet midpoints (boundaries):

* layers ``y_min ≤ y < y_max`` and regions (box, disc, band) override the base material in
  order, then the seeded noise s ~ U(0, amplitude) per cell gives
  :math:`k_\tau = k(1-\tau_p s)` and :math:`E_\tau = E(1-\tau_e s)` (seed §6.2);
* the fault (centre c, length h, width δ, angle θ, ``shape``) is the region ``fault``: cells
  whose centroid lies within δ/2 of the segment (``stadium``, the default) or in the
  h × δ rectangle, by the topology controller's :func:`topology.controller.fault_mask`, so
  the refinement zones, the damaged band without topology and the controller's initial
  damage are the same cells. It starts damaged: stiffness factor ρ0, Biot α_f and
  permeability γ_f k (``topology`` section);
* the well is the boundary ``well`` (facets whose midpoints lie on the segment) or the
  region ``well`` (cells in the disc).

Mesh-dependent problems (a fault band or a well that no cell resolves) are reported as
:class:`coupler.scene.SceneError` with the key path to change.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from components.flow import FlowParams
from components.materials import PoroMaterial
from components.mechanics import Fixed, MechanicsParams, RigidPlate, Roller, Traction
from components.mesh import Domain, RefinementZone, rectangle, with_rectangle_boundaries

from .adaptive import AdaptiveSettings
from .api import Simulation
from .scene import Fault, Issue, Layer, MaterialRegion, Scene, SceneError, Well
from .schedule import WellSchedule

__all__ = [
    "Components",
    "boundary_predicates",
    "build_adaptive_settings",
    "build_components",
    "build_domain",
    "build_flow_params",
    "build_material",
    "build_mechanics_params",
    "build_schedule",
    "build_simulation",
    "damaged_inputs",
    "fault_predicate",
    "initial_damage",
    "region_predicates",
]

Predicate = Callable[[NDArray[np.float64]], NDArray[np.bool_]]
_OUTWARD = {"left": (-1.0, 0.0), "right": (1.0, 0.0), "bottom": (0.0, -1.0), "top": (0.0, 1.0)}


class Components(NamedTuple):
    """What every backend needs: mesh, per-cell material and the two parameter sets."""

    domain: Domain
    material: PoroMaterial
    mechanics: MechanicsParams
    flow: FlowParams


# ---------------------------------------------------------------------------------------
# Geometry
# ---------------------------------------------------------------------------------------
def band_predicate(center: tuple[float, float], length: float, width: float, angle_deg: float) -> Predicate:
    """Points of the rotated rectangle |s| ≤ length/2, |n| ≤ width/2 (x has shape (2, n)).

    >>> inside = band_predicate((0.0, 0.0), 2.0, 0.2, 90.0)
    >>> inside(np.array([[0.0, 0.0, 0.5], [0.9, -1.1, 0.0]])).tolist()
    [True, False, False]
    """
    c = np.asarray(center, dtype=float)[:, None]
    th = math.radians(angle_deg)
    t = np.array([math.cos(th), math.sin(th)])
    n = np.array([-math.sin(th), math.cos(th)])
    eps = 1e-12 * max(length, width)

    def inside(x: NDArray[np.float64]) -> NDArray[np.bool_]:
        d = np.asarray(x, dtype=float) - c
        return (np.abs(t @ d) <= length / 2 + eps) & (np.abs(n @ d) <= width / 2 + eps)

    return inside


def fault_predicate(fault: Fault, margin: float = 0.0) -> Predicate:
    """The fault's cells (centroid test), optionally grown by ``margin`` on every side.

    One definition for every use of the fault: the region ``fault`` (damaged band when
    topology is off, initial damage of the controller, which reads that region) and the
    ``shape = "fault"`` refinement zones all call the controller's
    :func:`topology.controller.fault_mask` with ``fault.shape``. Growing a stadium (the
    points within δ/2 of the segment) by ``margin`` keeps the segment and widens the
    radius; a rectangle grows on all four sides.

    >>> from coupler.scene import Fault
    >>> f = Fault(center=(0.0, 0.0), length=1.0, width=0.2)
    >>> fault_predicate(f)(np.array([[0.55, 0.55, 0.0], [0.0, 0.09, 0.0]])).tolist()
    [True, False, True]
    """
    from topology.controller import fault_mask

    grow = 2 * margin if fault.shape == "rectangle" else 0.0

    def inside(x: NDArray[np.float64]) -> NDArray[np.bool_]:
        return fault_mask(np.asarray(x, dtype=float).T, center=fault.center, length=fault.length + grow,
                          width=fault.width + 2 * margin, angle_deg=fault.angle, shape=fault.shape)

    return inside


def _disc(center: tuple[float, float], radius: float) -> Predicate:
    c = np.asarray(center, dtype=float)[:, None]
    return lambda x: np.sum((np.asarray(x) - c) ** 2, axis=0) <= radius**2 * (1 + 1e-12)


def _box(x_min: float | None, x_max: float | None, y_min: float | None, y_max: float | None,
         *, half_open: bool = False) -> Predicate:
    lo = np.array([-np.inf if x_min is None else x_min, -np.inf if y_min is None else y_min])[:, None]
    hi = np.array([np.inf if x_max is None else x_max, np.inf if y_max is None else y_max])[:, None]
    if half_open:
        return lambda x: np.all((np.asarray(x) >= lo) & (np.asarray(x) < hi), axis=0)
    return lambda x: np.all((np.asarray(x) >= lo) & (np.asarray(x) <= hi), axis=0)


def shape_predicate(zone, scene: Scene) -> Predicate:
    """Predicate of a refinement zone or material region (box, disc, band, fault)."""
    if zone.shape == "box":
        return _box(zone.x_min, zone.x_max, zone.y_min, zone.y_max)
    if zone.shape == "disc":
        return _disc(zone.center, zone.radius)
    if zone.shape == "band":
        return band_predicate(zone.center, zone.length, zone.width, zone.angle)
    if zone.shape == "fault" and scene.fault is not None:
        return fault_predicate(scene.fault, zone.margin or 0.0)
    raise ValueError(f"shape {zone.shape!r} cannot be built")  # pragma: no cover - validated


def _segment_predicate(segment: tuple[tuple[float, float], tuple[float, float]], scale: float) -> Predicate:
    a, b = (np.asarray(p, dtype=float) for p in segment)
    ab = b - a
    L2 = float(ab @ ab)
    tol = 1e-9 * scale

    def on(x: NDArray[np.float64]) -> NDArray[np.bool_]:
        d = np.asarray(x, dtype=float) - a[:, None]
        s = (ab @ d) / L2 if L2 > 0 else np.zeros(d.shape[1])
        dist = np.linalg.norm(d - np.outer(ab, s), axis=0)
        return (dist <= tol) & (s >= -tol) & (s <= 1 + tol)

    return on


def boundary_predicates(scene: Scene) -> dict[str, Predicate]:
    """Extra named boundaries beyond the four sides (facet midpoints): the segment well."""
    w = scene.well
    if w is None or w.kind != "segment":
        return {}
    return {"well": _segment_predicate(w.segment, max(scene.domain.width, scene.domain.height))}


def _layer_predicate(layer: Layer) -> Predicate:
    return _box(None, None, layer.y_min, layer.y_max, half_open=True)


def region_predicates(scene: Scene) -> dict[str, Predicate]:
    """Named cell regions (centroids): material layers and regions, ``fault``, disc ``well``."""
    out: dict[str, Predicate] = {layer.name: _layer_predicate(layer) for layer in scene.material.layers}
    out.update({r.name: shape_predicate(r, scene) for r in scene.material.regions})
    if scene.fault is not None:
        out["fault"] = fault_predicate(scene.fault)
    if scene.well is not None and scene.well.kind == "disc":
        out["well"] = _disc(scene.well.center, scene.well.radius)
    return out


def _box_of(scene: Scene) -> tuple[float, float, float, float]:
    x0, y0 = scene.domain.origin
    return x0, y0, x0 + scene.domain.width, y0 + scene.domain.height


def build_domain(scene: Scene) -> Domain:
    """The refined rectangle with named boundaries (sides, well) and regions.

    >>> from coupler.scene import load_scene
    >>> from pathlib import Path
    >>> d = build_domain(load_scene(Path(__file__).parents[1] / "scenes" / "terzaghi.toml"))
    >>> sorted(d.boundaries)
    ['bottom', 'left', 'right', 'top']
    """
    zones = [RefinementZone(contains=shape_predicate(z, scene), size=z.size) for z in scene.mesh.refine]
    d = rectangle(scene.domain.width, scene.domain.height, scene.mesh.size,
                  origin=scene.domain.origin, zones=zones)
    d = with_rectangle_boundaries(d, _box_of(scene), extra=boundary_predicates(scene))
    d = d.with_regions(region_predicates(scene))
    _check_resolved(scene, d)
    return d


def _check_resolved(scene: Scene, d: Domain) -> None:
    issues: list[Issue] = []
    if scene.fault is not None and d.regions["fault"].size == 0:
        issues.append(Issue("fault.width", scene.fault.width,
                            "no cell centroid lies in the fault band; refine the mesh there "
                            "([[mesh.refine]] shape = 'fault')"))
    w: Well | None = scene.well
    if w is not None and w.kind == "segment" and d.boundaries["well"].size == 0:
        issues.append(Issue("well.segment", [list(p) for p in w.segment],
                            "the segment covers no boundary facet midpoint; lengthen it or refine there"))
    if w is not None and w.kind == "disc" and d.regions["well"].size == 0:
        issues.append(Issue("well.radius", w.radius, "no cell centroid lies in the well disc; refine there"))
    regions: list[Layer | MaterialRegion] = [*scene.material.layers, *scene.material.regions]
    for r in regions:
        if d.regions[r.name].size == 0:
            kind = "layers" if isinstance(r, Layer) else "regions"
            i = [x.name for x in getattr(scene.material, kind)].index(r.name)
            issues.append(Issue(f"material.{kind}[{i}]", r.name, "contains no cell centroid"))
    if issues:
        raise SceneError(issues)


# ---------------------------------------------------------------------------------------
# Material
# ---------------------------------------------------------------------------------------
def build_material(scene: Scene, domain: Domain) -> PoroMaterial:
    """Per-cell intact material: base values, layers and regions in order, then noise."""
    m, n = scene.material, domain.n_cells
    values = {k: np.full(n, float(getattr(m, k))) for k in ("E", "nu", "alpha", "biot_modulus", "permeability")}
    for zone in (*m.layers, *m.regions):
        cells = domain.regions[zone.name]
        for key, value in zone.overrides().items():
            values[key][cells] = value
    if m.noise is not None:
        s = np.random.default_rng(m.noise.seed).uniform(0.0, m.noise.amplitude, n)
        values["permeability"] *= 1.0 - m.noise.tau_p * s
        values["E"] *= 1.0 - m.noise.tau_e * s
    return PoroMaterial(viscosity=scene.fluid.viscosity, **values)


def initial_damage(scene: Scene, domain: Domain) -> NDArray[np.float64]:
    """Per-cell damage indicator at t = 0: 1 in the fault band, 0 elsewhere."""
    d = np.zeros(domain.n_cells)
    if scene.fault is not None:
        d[domain.regions["fault"]] = 1.0
    return d


def damaged_inputs(scene: Scene, material: PoroMaterial, damage: NDArray[np.float64]) -> dict[str, NDArray]:
    """Cell inputs for a 0/1 damage field: ρ = ρ0, α = α_f and k = k_f (or γ_f k) where damaged."""
    t = scene.topology
    hit = np.asarray(damage) > 0.5
    k_f = t.permeability_f if t.permeability_f is not None else t.permeability_contrast * material.permeability
    return {
        "stiffness_factor": np.where(hit, t.rho0, 1.0),
        "biot_alpha": np.where(hit, t.alpha_f, material.alpha),
        "permeability": np.where(hit, k_f, material.permeability),
    }


# ---------------------------------------------------------------------------------------
# Parameters
# ---------------------------------------------------------------------------------------
def build_mechanics_params(scene: Scene) -> MechanicsParams:
    """Boundary conditions by name, the load, the in-situ stress and the element."""
    bcs: list = []
    for b in scene.boundaries:
        if b.mechanics == "fixed":
            bcs.append(Fixed(boundary=b.name, value=b.value, components=b.components))
        elif b.mechanics == "roller":
            bcs.append(Roller(boundary=b.name))
        elif b.mechanics == "traction":
            bcs.append(Traction(boundary=b.name, traction=b.traction))
    if scene.load is not None:
        bcs.append(_load_condition(scene))
    s = scene.insitu_stress
    return MechanicsParams(
        element=scene.mechanics.element,  # type: ignore[arg-type]
        boundary_conditions=tuple(bcs),
        insitu_stress=(s.sxx, s.syy, s.sxy, s.szz),
        prestress_follows_damage=s.follows_damage,
        equilibrate_at_start=scene.mechanics.equilibrate_at_start,
    )


def _load_condition(scene: Scene) -> Traction | RigidPlate:
    load = scene.load
    assert load is not None
    if load.force is not None:
        return RigidPlate(boundary=load.boundary, force=load.force)
    nx, ny = _OUTWARD[load.boundary]
    return Traction(boundary=load.boundary, traction=(-load.traction * nx + 0.0, -load.traction * ny + 0.0))


def build_flow_params(scene: Scene) -> FlowParams:
    """Well, drained boundaries and the fixed-stress settings of the flow."""
    f = scene.flow
    return FlowParams(
        well="well" if scene.well is not None else None,
        drained=tuple(b.name for b in scene.boundaries if b.flow == "drained"),
        stabilisation=f.stabilisation,  # type: ignore[arg-type]
        stabilisation_scale=f.stabilisation_scale,
        bulk_modulus=f.bulk_modulus,  # type: ignore[arg-type]
        pressure_stabilisation=f.pressure_stabilisation,
        stress_exchange=resolved_stress_exchange(scene),  # type: ignore[arg-type]
    )


def resolved_stress_exchange(scene: Scene) -> str:
    """``flow.stress_exchange`` with ``auto`` resolved: vertex values for P2 mechanics, else cell means."""
    if scene.flow.stress_exchange != "auto":
        return scene.flow.stress_exchange
    return "vertices" if scene.mechanics.element == "P2" else "cell_mean"


def build_schedule(scene: Scene) -> WellSchedule:
    """p̄(t) = min(p0 + r t, cap)."""
    s = scene.schedule
    return WellSchedule(p0=s.p0, rate=s.rate, cap=s.cap)


def build_adaptive_settings(scene: Scene) -> AdaptiveSettings:
    """The step-size control of ``[time]`` with ``adaptive = true``; the accuracy sets it all.

    ``p_ref`` is ``time.pressure_scale``, else |p̄(end)| of the schedule, else (None) the
    largest |p| after the first step. The coupling tolerance is ``coupling_fraction`` × the
    predicted local error with the scene's ``coupling.rel_tol`` as its floor. An event is
    crossed by ``event_dt``, by default the time in which the ramp moves p̄ by
    accuracy·p_ref (the p_c resolution the accuracy asks for), kept in [dt_min, dt_max].

    >>> from coupler.scene import load_scene
    >>> from pathlib import Path
    >>> a = build_adaptive_settings(load_scene(Path(__file__).parents[1] / "scenes" / "insitu_uniaxial.toml",
    ...                                        ["time.adaptive=true"]))
    >>> a.p_ref, round(a.event_dt, 3), a.coupling_floor
    (8000000.0, 43.2, 1e-08)
    """
    t = scene.time
    sched = build_schedule(scene)
    p_ref = t.pressure_scale if t.pressure_scale is not None else (abs(sched(t.end)) or None)
    event_dt = t.event_dt
    if event_dt is None and p_ref is not None and sched.rate != 0:
        event_dt = float(np.clip(t.target * p_ref / abs(sched.rate), t.step_min, t.step_max))
    return AdaptiveSettings(accuracy=t.target, p_ref=p_ref, dt_min=t.step_min, dt_max=t.step_max,
                            coupling_fraction=t.fraction, coupling_floor=scene.coupling.rel_tol,
                            event_dt=event_dt)


def build_components(scene: Scene) -> Components:
    """Domain, material, mechanics and flow parameters of a scene (any backend).

    >>> from coupler.scene import load_scene
    >>> from pathlib import Path
    >>> c = build_components(load_scene(Path(__file__).parents[1] / "scenes" / "mandel.toml"))
    >>> [type(bc).__name__ for bc in c.mechanics.boundary_conditions], c.flow.drained
    (['Roller', 'Roller', 'RigidPlate'], ('right',))
    """
    domain = build_domain(scene)
    material = build_material(scene, domain)
    return Components(domain, material, build_mechanics_params(scene), build_flow_params(scene))


def build_simulation(scene: Scene, components: Components | None = None, *,
                     damage: NDArray[np.float64] | None = None, start_time: float = 0.0) -> Simulation:
    """In-process components with the initial damage applied, a coupler, and the schedule.

    ``components`` and ``damage`` default to :func:`build_components` and
    :func:`initial_damage`; a resumed run passes the checkpointed ones. The damage inputs
    are set *before* the coupler initialises, so σ̄⁰ handed to the flow sees them.
    """
    domain, material, mech, flow = components or build_components(scene)
    damage = initial_damage(scene, domain) if damage is None else damage
    return Simulation.build(domain, material, mech, flow, scene.coupling.settings(),
                            schedule=build_schedule(scene), initial_pressure=scene.initial.pressure,
                            cell_inputs=damaged_inputs(scene, material, damage), start_time=start_time)
