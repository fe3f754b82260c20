"""A serialisable *component spec*: everything needed to rebuild a component on a fixed mesh.

A :class:`ComponentSpec` holds the :class:`~components.mesh.Domain` (mesh, named boundaries
and regions), the per-cell :class:`~components.materials.PoroMaterial`, and the mechanics and
flow parameter dataclasses. The exporter writes it into every FMU's resources and the FMU
facade rebuilds its solver from it, so an FMU carries its scene and needs no scene file.

The file is one ``.npz`` archive, read with ``allow_pickle=False``: arrays are stored as
arrays (mesh points and cells, facets for a consistency check, boundary facets, region
cells, material fields) and the parameter dataclasses as JSON. Dataclasses are tagged with
their import path, restricted to this project's packages, so new boundary-condition types
round-trip without changes here.

Examples
--------
>>> import tempfile, pathlib
>>> from components.mesh import rectangle
>>> from components.materials import PoroMaterial
>>> from components.mechanics import Fixed, MechanicsParams
>>> from components.flow import FlowParams
>>> d = rectangle(1.0, 1.0, 0.5)
>>> mat = PoroMaterial.uniform(d.n_cells, E=1e9, nu=0.25, alpha=1.0, biot_modulus=1e10,
...                            permeability=1e-15, viscosity=1e-3)
>>> spec = ComponentSpec(domain=d, material=mat,
...                      mechanics=MechanicsParams(boundary_conditions=(Fixed(boundary="bottom"),)),
...                      flow=FlowParams(drained=("top",)))
>>> path = spec.save(pathlib.Path(tempfile.mkdtemp()) / "spec.npz")
>>> again = ComponentSpec.load(path)
>>> again.mesh_sha256 == spec.mesh_sha256, again.mechanics == spec.mechanics
(True, True)
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from skfem import MeshTri

from components.flow import FlowParams, FlowSolver
from components.materials import PoroMaterial
from components.mechanics import MechanicsParams, MechanicsSolver
from components.mesh import Domain

__all__ = ["COMPONENTS", "ComponentSpec", "SpecError", "mesh_sha256"]

#: component kinds a spec can build
COMPONENTS = ("mechanics", "flow")

_FORMAT = "tdfrac-component-spec/1"
#: packages whose dataclasses may be rebuilt from a spec file
_ALLOWED_MODULES = ("components.", "coupler.")


class SpecError(ValueError):
    """A spec file is malformed, from another format version, or inconsistent."""


def mesh_sha256(mesh: MeshTri) -> str:
    """SHA-256 of the mesh geometry and connectivity (points as <f8, cells as <i8).

    Two components with equal hashes index nodes and cells identically.

    >>> from components.mesh import rectangle
    >>> len(mesh_sha256(rectangle(1.0, 1.0, 0.5).mesh))
    64
    """
    p = np.ascontiguousarray(mesh.p, dtype="<f8")
    t = np.ascontiguousarray(mesh.t, dtype="<i8")
    h = hashlib.sha256(b"tdfrac-mesh/1")
    for a in (p, t):
        h.update(np.asarray(a.shape, dtype="<i8").tobytes())
        h.update(a.tobytes())
    return h.hexdigest()


@dataclass(frozen=True, kw_only=True)
class ComponentSpec:
    """Mesh, material and parameters of a mechanics/flow pair on one fixed mesh."""

    domain: Domain
    material: PoroMaterial
    mechanics: MechanicsParams
    flow: FlowParams
    #: free-form provenance (scene name, ``--set`` overrides, ...)
    metadata: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.material.n_cells != self.domain.n_cells:
            raise SpecError(f"spec: material has {self.material.n_cells} cells, mesh has {self.domain.n_cells}")

    # -- construction -----------------------------------------------------------------
    @classmethod
    def from_components(cls, mechanics: MechanicsSolver, flow: FlowSolver,
                        metadata: Mapping[str, str] | None = None) -> ComponentSpec:
        """Spec of two in-process solvers that share a domain and material."""
        if mesh_sha256(mechanics.domain.mesh) != mesh_sha256(flow.domain.mesh):
            raise SpecError("spec: mechanics and flow are on different meshes")
        return cls(domain=mechanics.domain, material=mechanics.material, mechanics=mechanics.params,
                   flow=flow.params, metadata=dict(metadata or {}))

    def build(self, component: str) -> MechanicsSolver | FlowSolver:
        """A fresh in-process solver of kind ``mechanics`` or ``flow``."""
        if component == "mechanics":
            return MechanicsSolver(self.domain, self.material, self.mechanics)
        if component == "flow":
            return FlowSolver(self.domain, self.material, self.flow)
        raise SpecError(f"spec: unknown component {component!r}; allowed {', '.join(COMPONENTS)}")

    # -- identity ---------------------------------------------------------------------
    @property
    def n_nodes(self) -> int:
        return self.domain.n_nodes

    @property
    def n_cells(self) -> int:
        return self.domain.n_cells

    @property
    def mesh_sha256(self) -> str:
        return mesh_sha256(self.domain.mesh)

    # -- file format --------------------------------------------------------------------
    def to_arrays(self) -> dict[str, np.ndarray]:
        """The npz payload (deterministic for a given spec)."""
        m = self.domain.mesh
        out: dict[str, np.ndarray] = {
            "format": np.asarray(_FORMAT),
            "mesh_p": np.asarray(m.p, dtype=float),
            "mesh_t": np.asarray(m.t, dtype=np.int64),
            "mesh_facets": np.asarray(m.facets, dtype=np.int64),
        }
        for k, v in self.domain.boundaries.items():
            out[f"boundary:{k}"] = np.asarray(v, dtype=np.int64)
        for k, v in self.domain.regions.items():
            out[f"region:{k}"] = np.asarray(v, dtype=np.int64)
        scalars: dict[str, Any] = {}
        for f in dataclasses.fields(self.material):
            v = getattr(self.material, f.name)
            if isinstance(v, np.ndarray):
                out[f"material:{f.name}"] = np.asarray(v, dtype=float)
            else:
                scalars[f.name] = _encode(v)
        doc = {"material_scalars": scalars, "mechanics": _encode(self.mechanics),
               "flow": _encode(self.flow), "metadata": dict(self.metadata)}
        out["params_json"] = np.asarray(json.dumps(doc, sort_keys=True))
        return out

    def save(self, path: str | Path) -> Path:
        """Write the spec to ``path`` (``.npz``) and return the path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("wb") as fh:
            np.savez(fh, **self.to_arrays())
        return path

    @classmethod
    def load(cls, path: str | Path) -> ComponentSpec:
        """Read a spec written by :meth:`save`."""
        with np.load(Path(path), allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
        fmt = str(data.get("format", ""))
        if fmt != _FORMAT:
            raise SpecError(f"{path}: spec format {fmt!r}, this tdfrac reads {_FORMAT!r}")
        mesh = MeshTri(data["mesh_p"], data["mesh_t"])
        if not np.array_equal(mesh.facets, data["mesh_facets"]):
            raise SpecError(f"{path}: facet numbering differs after reload; named boundaries would be wrong")
        domain = Domain(
            mesh=mesh,
            boundaries={k.split(":", 1)[1]: v for k, v in data.items() if k.startswith("boundary:")},
            regions={k.split(":", 1)[1]: v for k, v in data.items() if k.startswith("region:")},
        )
        doc = json.loads(str(data["params_json"]))
        arrays = {k.split(":", 1)[1]: v for k, v in data.items() if k.startswith("material:")}
        scalars = {k: _decode(v) for k, v in doc["material_scalars"].items()}
        material = PoroMaterial(**arrays, **scalars)
        return cls(domain=domain, material=material, mechanics=_decode(doc["mechanics"]),
                   flow=_decode(doc["flow"]), metadata=dict(doc.get("metadata", {})))

    def sha256(self) -> str:
        """SHA-256 of the full spec content (mesh, material, parameters, metadata)."""
        h = hashlib.sha256(b"tdfrac-spec/1")
        for k, v in sorted(self.to_arrays().items()):
            h.update(k.encode())
            h.update(str(v.dtype).encode() + np.asarray(v.shape, dtype="<i8").tobytes())
            h.update(np.ascontiguousarray(v).tobytes())
        return h.hexdigest()


# -- JSON encoding of parameter dataclasses --------------------------------------------------
def _encode(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        cls = type(obj)
        d = {f.name: _encode(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
        return {"__dataclass__": f"{cls.__module__}:{cls.__qualname__}", "fields": d}
    if isinstance(obj, np.ndarray):
        return {"__ndarray__": [_encode(float(x)) for x in obj.reshape(-1)], "shape": list(obj.shape)}
    if isinstance(obj, tuple):
        return {"__tuple__": [_encode(v) for v in obj]}
    if isinstance(obj, list):
        return [_encode(v) for v in obj]
    if isinstance(obj, dict):
        return {"__dict__": [[_encode(k), _encode(v)] for k, v in obj.items()]}
    if isinstance(obj, float | np.floating) and not math.isfinite(obj):
        return {"__float__": repr(float(obj))}
    if isinstance(obj, np.generic):
        return obj.item()
    if obj is None or isinstance(obj, bool | int | float | str):
        return obj
    raise SpecError(f"spec: cannot serialise {type(obj).__name__} value {obj!r}")


def _decode(obj: Any) -> Any:
    if isinstance(obj, list):
        return [_decode(v) for v in obj]
    if not isinstance(obj, dict):
        return obj
    if "__dataclass__" in obj:
        module, _, qualname = obj["__dataclass__"].partition(":")
        if not module.startswith(_ALLOWED_MODULES):
            raise SpecError(f"spec: refusing to build {obj['__dataclass__']!r} (not a tdfrac type)")
        cls: Any = importlib.import_module(module)
        for part in qualname.split("."):
            cls = getattr(cls, part)
        if not dataclasses.is_dataclass(cls):
            raise SpecError(f"spec: {obj['__dataclass__']!r} is not a dataclass")
        return cls(**{k: _decode(v) for k, v in obj["fields"].items()})
    if "__ndarray__" in obj:
        return np.asarray([_decode(v) for v in obj["__ndarray__"]], dtype=float).reshape(obj["shape"])
    if "__tuple__" in obj:
        return tuple(_decode(v) for v in obj["__tuple__"])
    if "__dict__" in obj:
        return {_decode(k): _decode(v) for k, v in obj["__dict__"]}
    if "__float__" in obj:
        return float(obj["__float__"])
    raise SpecError(f"spec: unknown JSON object {sorted(obj)}")
