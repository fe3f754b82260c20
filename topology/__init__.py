"""Topological-derivative damage: the formula, the controller of seed Algorithm 1, refinement.

Public API
----------
* :mod:`topology.derivative`: the checked topological derivative (physics.md §1.3).
* :class:`TopologyController`: nucleation/propagation between coupling steps.
* :class:`TopologySettings`, :class:`RefinementSettings`, :data:`CALIBRATION_C`.
* :func:`build_controller`: a controller from a scene and a built simulation (for the
  scene runner).
* :class:`QuasiStaticSimulation`: the mechanics-only drained driver (Griffith tests).

Runner protocol
---------------
::

    sim = Simulation.build(...)                  # from the scene
    ctl = build_controller(scene, sim)           # None if topology is disabled
    sim = ctl.simulation                         # may be new: the fault was applied
    for t in times:
        report = sim.step(t - sim.time)
        events = ctl.after_step(sim, report)
        sim = ctl.simulation                     # new object after a refinement (new mesh)
        ...outputs: ctl.damage, sim.field(...), ctl.summary()

When ``ctl.mesh_changed`` is true the mesh changed: cell and node counts differ from the
previous output, so writers must write a new mesh. Checkpoints store ``ctl.get_state()``
next to the component states; ``state.mesh`` then holds the refined mesh.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from .contact import ContactRule
from .controller import (
    CALIBRATION_C,
    ControllerState,
    NucleationEvent,
    RefinementSettings,
    TopologyController,
    TopologySettings,
    fault_mask,
    principal_direction,
    select_beta,
    topological_derivative_cells,
)
from .quasistatic import QuasiStaticSimulation

__all__ = [
    "CALIBRATION_C",
    "ControllerState",
    "NucleationEvent",
    "QuasiStaticSimulation",
    "RefinementSettings",
    "TopologyController",
    "TopologySettings",
    "build_controller",
    "fault_mask",
    "principal_direction",
    "select_beta",
    "settings_from_scene",
    "topological_derivative_cells",
]

_MISSING = object()


def _get(obj: Any, key: str, default: Any = _MISSING) -> Any:
    """``obj.key`` or ``obj[key]`` (dataclasses or dicts from the scene loader)."""
    if obj is None:
        return default
    v = obj.get(key, _MISSING) if isinstance(obj, Mapping) else getattr(obj, key, _MISSING)
    if v is _MISSING:
        if default is _MISSING:
            raise KeyError(f"scene: missing '{key}'")
        return default
    return v


def _first(obj: Any, keys: tuple[str, ...], default: Any = None) -> Any:
    for k in keys:
        v = _get(obj, k, None)
        if v is not None:
            return v
    return default


def settings_from_scene(scene: Any, *, insitu_nonzero: bool = False,
                        insitu_compressive: bool = False) -> TopologySettings | None:
    """:class:`TopologySettings` from the scene's ``topology`` and ``fault`` sections.

    Keys of ``topology`` (SI values): ``enabled``, ``fracture_energy`` [J/m²], ``rho0``,
    ``alpha_f``, ``permeability_contrast`` (or ``k_f`` / ``permeability_f`` [m²]),
    ``inclusion_diameter`` [m], ``nucleation_fraction``, ``calibration``,
    ``prestress_follows_damage`` (default: true when there is an in-situ stress),
    ``unilateral`` (no nucleation where tr e ≤ 0; default: on when damaged cells shed a
    compressive in-situ stress, see docs/topology.md), ``max_inner_iterations``, ``per_front``, and ``refinement``
    with ``enabled``, ``size`` [m],
    ``radius`` [m], ``ahead`` [m], ``trigger`` [m], ``max_cells``, ``direction`` and
    ``candidates`` [m]. δ is ``fault.width`` (or ``topology.delta``).
    """
    topo = _get(scene, "topology", None)
    if topo is None or not bool(_get(topo, "enabled", True)):
        return None
    fault = _get(scene, "fault", None)
    delta = _first(topo, ("delta",)) or _first(fault, ("width", "delta"))
    if delta is None:
        raise KeyError("scene: topology needs fault.width (δ) or topology.delta")
    ref = _get(topo, "refinement", None)
    refinement = RefinementSettings(
        enabled=bool(_get(ref, "enabled", False)) if ref is not None else False,
        size=_first(ref, ("size",)), radius=_first(ref, ("radius",)), trigger=_first(ref, ("trigger",)),
        ahead=_first(ref, ("ahead",)), candidates=_first(ref, ("candidates",)),
        direction=str(_get(ref, "direction", "damage")) if ref is not None else "damage",
        max_cells=int(_get(ref, "max_cells", 2_000_000)) if ref is not None else 2_000_000)
    kw: dict[str, Any] = {
        "fracture_energy": float(_get(topo, "fracture_energy")),
        "delta": float(delta),
        "rho0": float(_get(topo, "rho0", 1e-5)),
        "alpha_f": float(_get(topo, "alpha_f", 1.0)),
        "permeability_contrast": float(_first(topo, ("permeability_contrast", "contrast"), 1e3)),
        "permeability_f": _first(topo, ("permeability_f", "k_f")),
        "inclusion_diameter": _first(topo, ("inclusion_diameter",)),
        "nucleation_fraction": float(_get(topo, "nucleation_fraction", 1.0)),
        "calibration": float(_first(topo, ("calibration",), CALIBRATION_C)),
        "prestress_follows_damage": bool(_get(topo, "prestress_follows_damage", insitu_nonzero)),
        "max_inner_iterations": int(_get(topo, "max_inner_iterations", 400)),
        "on_unsettled": str(_get(topo, "on_unsettled", "continue")),
        "per_front": bool(_get(topo, "per_front", True)),
        "unilateral": bool(_first(topo, ("unilateral",), insitu_compressive)),
        "insitu_in_derivative": bool(_get(topo, "insitu_in_derivative", False)),
        "refinement": refinement,
    }
    if kw["permeability_f"] is not None:
        kw["permeability_f"] = float(kw["permeability_f"])
    return TopologySettings(**kw)


def _fault_cells(scene: Any, sim: Any) -> np.ndarray | None:
    fault = _get(scene, "fault", None)
    if fault is None or _get(fault, "length", None) is None:
        return None
    return fault_mask(sim.domain.centroids, center=tuple(_get(fault, "center", (0.0, 0.0))),
                      length=float(_get(fault, "length")), width=float(_get(fault, "width")),
                      angle_deg=float(_get(fault, "angle", 0.0)), shape=str(_get(fault, "shape", "stadium")))


def build_controller(scene: Any, sim: Any, *, log: Any = None) -> TopologyController | None:
    """The controller for a scene's ``topology`` section, or None when it is disabled.

    The initial damage is the scene's fault (cells within ``fault.width``/2 of the fault
    segment, or the region named ``fault`` if the domain has one). The in-situ stress is
    the mechanics' ``insitu_stress`` parameter. When the mechanics'
    ``prestress_follows_damage`` is ``"open"`` (scene ``insitu_stress.follows_damage = "open"``)
    the controller gets a :class:`topology.contact.ContactRule`: damaged cells shed σ0 only
    while open. The returned controller has already applied the fault: **continue with**
    ``controller.simulation`` (a rebuilt Simulation).
    """
    params = getattr(sim.mechanics, "params", None)
    s0 = None if params is None else np.asarray(params.insitu_stress, dtype=float)
    if s0 is None:
        s0v = _get(scene, "insitu_stress", None)
        s0 = None if s0v is None else np.asarray(_insitu_tuple(s0v), dtype=float)
    nonzero = s0 is not None and bool(np.any(s0 != 0))
    follows = bool(params.prestress_follows_damage) if params is not None else nonzero
    compressive = nonzero and follows and bool(np.any(np.asarray(s0)[..., :2] < 0))
    settings = settings_from_scene(scene, insitu_nonzero=nonzero, insitu_compressive=compressive)
    if settings is None:
        return None
    mode = params.prestress_follows_damage if params is not None else None
    if params is not None and settings.prestress_follows_damage != (mode is True):
        # the controller's D_T and the mechanics must agree on ζ ("open": the inclusion is
        # nucleated closed and keeps σ0 in D_T, see topology.contact)
        settings = _replace(settings, prestress_follows_damage=mode is True)
    topo = _get(scene, "topology", None)
    contact = ContactRule(law=str(_get(topo, "contact_law", "binary"))) if mode == "open" else None
    dmg = None
    if "fault" in getattr(sim.domain, "regions", {}):
        dmg = np.zeros(sim.domain.n_cells, dtype=bool)
        dmg[sim.domain.regions["fault"]] = True
    else:
        dmg = _fault_cells(scene, sim)
    return TopologyController(sim, settings, initial_damage=dmg, insitu_stress=s0 if nonzero else None, log=log,
                              contact=contact)


def _replace(s: TopologySettings, **kw: Any) -> TopologySettings:
    from dataclasses import replace

    return replace(s, **kw)


def _insitu_tuple(v: Any) -> tuple[float, float, float, float]:
    if isinstance(v, Mapping):
        return (float(v.get("xx", 0.0)), float(v.get("yy", 0.0)), float(v.get("xy", 0.0)),
                float(v.get("zz", 0.0)))
    t = tuple(float(x) for x in v)
    return t + (0.0,) * (4 - len(t)) if len(t) < 4 else t[:4]
