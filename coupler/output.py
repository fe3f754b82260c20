"""Output files of a run, all written atomically (temporary file + ``os.replace``).

Layout of an output directory::

    summary.json          resolved scene, versions, timings, iterations, topology results
    events.json           topology events (nucleations), when there are any
    probes.csv            time [s], then one column per probe (SI), one row per output time
    fields.pvd            ParaView collection of the VTU series (open this one)
    fields/step_NNNNNN.vtu  one mesh per output time: the mesh may change when the
                          topology controller refines
    figures/*.png         pressure and damage maps at chosen times, probe histories
    checkpoint.pkl        state for ``tdfrac run --resume``

A killed run therefore never leaves a half-written file: a reader sees the previous
version or the new one. Non-finite numbers are never written; :class:`OutputError` is
raised instead.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import pickle
import xml.etree.ElementTree as ET
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from components.mesh import Domain

from .scene import Probe

__all__ = [
    "OutputError",
    "ProbeSampler",
    "atomic_path",
    "atomic_write",
    "check_finite",
    "load_pickle",
    "plot_probes",
    "plot_scene",
    "plot_snapshot",
    "save_pickle",
    "write_json",
    "write_probes_csv",
    "write_pvd",
    "write_vtu",
]

NODE_FIELDS = ("pressure", "displacement")
CELL_FIELDS = ("mean_total_stress", "damage", "permeability")


class OutputError(RuntimeError):
    """An output would contain NaN/inf or could not be written."""


# ---------------------------------------------------------------------------------------
# Atomic writes
# ---------------------------------------------------------------------------------------
@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on success it replaces ``path`` atomically.

    The temporary keeps the suffix of ``path`` (writers that pick the format from it work).

    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> with atomic_path(d / "a.txt") as tmp:
    ...     _ = tmp.write_text("hello")
    >>> (d / "a.txt").read_text(), sorted(p.name for p in d.iterdir())
    ('hello', ['a.txt'])
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")
    try:
        yield tmp
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def atomic_write(path: str | Path, data: str | bytes) -> None:
    """Write text or bytes to ``path`` atomically."""
    with atomic_path(path) as tmp:
        if isinstance(data, str):
            tmp.write_text(data, encoding="utf-8")
        else:
            tmp.write_bytes(data)


def check_finite(what: str, values: Any) -> None:
    """Raise :class:`OutputError` if ``values`` holds NaN or inf (names the first index).

    >>> check_finite("pressure", [1.0, float("nan")])
    Traceback (most recent call last):
    ...
    coupler.output.OutputError: pressure: non-finite value nan at index 1; nothing was written
    """
    arr = np.asarray(values, dtype=float).reshape(-1)
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        i = int(bad[0])
        raise OutputError(f"{what}: non-finite value {float(arr[i])!r} at index {i}; nothing was written")


def _finite_json(obj: Any, where: str = "summary") -> Any:
    if isinstance(obj, float) and not math.isfinite(obj):
        raise OutputError(f"{where}: non-finite value {obj!r}; nothing was written")
    if isinstance(obj, Mapping):
        return {k: _finite_json(v, f"{where}.{k}") for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite_json(v, f"{where}[{i}]") for i, v in enumerate(obj)]
    if isinstance(obj, np.generic | np.ndarray):
        return _finite_json(obj.tolist(), where)
    return obj


def write_json(path: str | Path, obj: Mapping[str, Any]) -> None:
    """Write strict JSON (no NaN/inf) atomically."""
    atomic_write(path, json.dumps(_finite_json(obj), indent=2, allow_nan=False) + "\n")


def save_pickle(path: str | Path, obj: Any) -> None:
    """Pickle ``obj`` atomically (checkpoints)."""
    atomic_write(path, pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL))


def load_pickle(path: str | Path) -> Any:
    """Read a pickle written by :func:`save_pickle`."""
    with open(path, "rb") as fh:
        return pickle.load(fh)


# ---------------------------------------------------------------------------------------
# Probes
# ---------------------------------------------------------------------------------------
def _barycentric(domain: Domain, point: tuple[float, float]) -> tuple[int, NDArray[np.float64]]:
    """Cell containing ``point`` and its barycentric coordinates (closest cell on edges)."""
    p, t = domain.mesh.p, domain.mesh.t
    a, b, c = p[:, t[0]], p[:, t[1]], p[:, t[2]]
    x = np.asarray(point, dtype=float)[:, None]
    det = (b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1])
    l1 = ((x[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (x[1] - a[1])) / det
    l2 = ((b[0] - a[0]) * (x[1] - a[1]) - (x[0] - a[0]) * (b[1] - a[1])) / det
    lam = np.stack([1 - l1 - l2, l1, l2])
    cell = int(np.argmax(lam.min(axis=0)))
    if lam[:, cell].min() < -1e-8:
        raise OutputError(f"probe point {tuple(point)} lies outside the mesh")
    return cell, np.clip(lam[:, cell], 0.0, 1.0) / np.clip(lam[:, cell], 0.0, 1.0).sum()


class ProbeSampler:
    """Point values of the fields: P1 interpolation of nodal fields, cell value of cell fields.

    >>> from components.mesh import rectangle
    >>> from coupler.scene import Probe
    >>> d = rectangle(1.0, 1.0, 0.5)
    >>> s = ProbeSampler(d, [Probe(name="p", field="pressure", at=(0.3, 0.6))])
    >>> round(s.sample({"pressure": d.mesh.p[0] + 2 * d.mesh.p[1]})["p"], 12)
    1.5
    """

    def __init__(self, domain: Domain, probes: Sequence[Probe]) -> None:
        self.domain, self.probes = domain, tuple(probes)
        self._where = [_barycentric(domain, pr.at) for pr in self.probes]

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.probes]

    def sample(self, fields: Mapping[str, NDArray[np.float64]]) -> dict[str, float]:
        """Probe values from a snapshot (``pressure``, ``displacement`` (n, 2), cell fields)."""
        out = {}
        t = self.domain.mesh.t
        for pr, (cell, lam) in zip(self.probes, self._where, strict=True):
            if pr.field in ("pressure", "displacement_x", "displacement_y"):
                v = (fields["pressure"] if pr.field == "pressure"
                     else fields["displacement"][:, "xy".index(pr.field[-1])])
                out[pr.name] = float(lam @ np.asarray(v)[t[:, cell]])
            else:
                out[pr.name] = float(np.asarray(fields[pr.field])[cell])
        return out


def write_probes_csv(path: str | Path, names: Sequence[str], rows: Sequence[Sequence[float]]) -> None:
    """``time`` then one column per probe; floats written exactly (shortest round-trip repr)."""
    lines = [",".join(["time", *names])]
    for row in rows:
        check_finite(f"probes.csv row at t = {row[0]!r}", row)
        lines.append(",".join(repr(float(v)) for v in row))
    atomic_write(path, "\n".join(lines) + "\n")


# ---------------------------------------------------------------------------------------
# Fields: VTU series + PVD
# ---------------------------------------------------------------------------------------
def write_vtu(path: str | Path, domain: Domain, fields: Mapping[str, NDArray[np.float64]]) -> None:
    """One VTU file: nodal fields as point data (displacement padded to 3D), cell fields as cell data."""
    import meshio

    p = domain.mesh.p
    points = np.column_stack([p[0], p[1], np.zeros(p.shape[1])])
    point_data, cell_data = {}, {}
    for name, value in fields.items():
        check_finite(f"{name} in {Path(path).name}", value)
        v = np.asarray(value, dtype=float)
        if name in NODE_FIELDS:
            point_data[name] = np.column_stack([v, np.zeros(v.shape[0])]) if v.ndim == 2 else v
        else:
            cell_data[name] = [v]
    mesh = meshio.Mesh(points, [("triangle", domain.mesh.t.T.astype(np.int64))],
                       point_data=point_data, cell_data=cell_data)
    with atomic_path(path) as tmp:
        meshio.write(tmp, mesh, file_format="vtu")


def write_pvd(path: str | Path, records: Sequence[tuple[float, str]]) -> None:
    """ParaView collection listing (time, relative VTU path) records."""
    root = ET.Element("VTKFile", type="Collection", version="0.1", byte_order="LittleEndian")
    coll = ET.SubElement(root, "Collection")
    for time, file in records:
        ET.SubElement(coll, "DataSet", timestep=repr(float(time)), group="", part="0", file=file)
    ET.indent(root)
    atomic_write(path, '<?xml version="1.0"?>\n' + ET.tostring(root, encoding="unicode") + "\n")


# ---------------------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------------------
def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


@dataclass(frozen=True)
class _Map:
    name: str
    label: str
    scale: float


_MAPS = {"pressure": _Map("pressure", "pressure [MPa]", 1e-6), "damage": _Map("damage", "damage [-]", 1.0)}


def _save(fig: Any, path: Path) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)


def plot_snapshot(vtu: str | Path, field: str, time: float, path: str | Path) -> None:
    """Map of ``pressure`` (point data) or ``damage`` (cell data) read back from a VTU file."""
    import meshio

    plt = _pyplot()
    m = meshio.read(vtu)
    tri = m.cells_dict["triangle"]
    spec = _MAPS[field]
    extent = np.ptp(m.points[:, :2], axis=0)
    aspect = float(extent[0] / extent[1])
    size = (10.0, 8.5 / aspect + 1.6) if aspect >= 1.6 else (4.5 * max(aspect, 0.3) + 2.0, 5.0)
    fig, ax = plt.subplots(figsize=size, layout="constrained")
    if field in m.point_data:
        pc = ax.tripcolor(m.points[:, 0], m.points[:, 1], tri, m.point_data[field] * spec.scale, shading="gouraud")
    else:
        pc = ax.tripcolor(m.points[:, 0], m.points[:, 1], tri, facecolors=m.cell_data[field][0] * spec.scale)
    fig.colorbar(pc, ax=ax, label=spec.label, shrink=0.9)
    ax.set(aspect="equal", xlabel="x [m]", ylabel="y [m]", title=f"{field} at t = {time:.6g} s")
    _save(fig, Path(path))
    plt.close(fig)


def plot_probes(times: Sequence[float], names: Sequence[str], values: NDArray[np.float64],
                fields: Sequence[str], path: str | Path) -> None:
    """Probe histories, one panel per probe, SI units."""
    plt = _pyplot()
    n = max(len(names), 1)
    fig, axes = plt.subplots(n, 1, figsize=(7, 2.2 * n), sharex=True, squeeze=False)
    for i, (name, fld) in enumerate(zip(names, fields, strict=True)):
        ax = axes[i, 0]
        ax.plot(times, values[:, i], marker=".")
        ax.set_ylabel(f"{name}\n{fld} [{_UNITS.get(fld, '-')}]")
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("time [s]")
    fig.tight_layout()
    _save(fig, Path(path))
    plt.close(fig)


_UNITS = {"pressure": "Pa", "displacement_x": "m", "displacement_y": "m", "mean_total_stress": "Pa",
          "damage": "-", "permeability": "m^2"}


def _band_outline(center, length, width, angle_deg) -> NDArray[np.float64]:
    th = math.radians(angle_deg)
    t, n = np.array([math.cos(th), math.sin(th)]), np.array([-math.sin(th), math.cos(th)])
    c = np.asarray(center, dtype=float)
    signs = ((-1, -1), (1, -1), (1, 1), (-1, 1), (-1, -1))
    corners = [c + sa * length / 2 * t + sb * width / 2 * n for sa, sb in signs]
    return np.array(corners)


def _draw_features(ax: Any, scene: Any, domain: Domain) -> None:
    """Named boundaries (coloured), fault outline, well, probes."""
    m = domain.mesh
    colours = {"left": "tab:blue", "right": "tab:orange", "bottom": "tab:green", "top": "tab:purple",
               "well": "tab:red"}
    for name, facets in domain.boundaries.items():
        seg = m.p[:, m.facets[:, facets]]
        lw = 5 if name == "well" else 3
        for k in range(seg.shape[2]):
            ax.plot(seg[0, :, k], seg[1, :, k], color=colours.get(name, "k"), lw=lw,
                    label=name if k == 0 else None, solid_capstyle="butt")
    if scene.fault is not None:
        f = scene.fault
        xy = _band_outline(f.center, f.length, f.width, f.angle)
        ax.plot(xy[:, 0], xy[:, 1], color="crimson", lw=1.5, label="fault")
    if scene.well is not None and scene.well.kind == "disc":
        circle = _pyplot().Circle(scene.well.center, scene.well.radius, fill=False, color="tab:red", lw=2,
                                  label="well")
        ax.add_patch(circle)
    for pr in scene.output.probes:
        ax.plot(*pr.at, marker="x", color="k", ms=7)
        ax.annotate(pr.name, pr.at, textcoords="offset points", xytext=(4, 4), fontsize=8)


def _scene_axes(plt: Any, width: float, height: float) -> tuple[Any, list[Any]]:
    """Three panels stacked for wide domains, side by side otherwise, sized by aspect ratio."""
    aspect = width / height
    if aspect >= 1.6:
        fig, axes = plt.subplots(3, 1, figsize=(10, 3 * (8.5 / aspect + 1.3) + 0.8), layout="constrained")
    else:
        panel = 4.5 * min(max(aspect, 0.3), 1.6) + 1.6
        fig, axes = plt.subplots(1, 3, figsize=(3 * panel, 5.5), layout="constrained")
    return fig, list(np.ravel(axes))


def plot_scene(scene: Any, domain: Domain, material: Any, path: str | Path) -> None:
    """Mesh with named boundaries, fault, well and probes; Young's modulus; permeability."""
    plt = _pyplot()
    m = domain.mesh
    fig, (ax0, ax1, ax2) = _scene_axes(plt, scene.domain.width, scene.domain.height)
    ax0.triplot(m.p[0], m.p[1], m.t.T, color="0.75", lw=0.4)
    _draw_features(ax0, scene, domain)
    ax0.set_title(f"{scene.name or 'scene'}\n{domain.n_cells} cells, {domain.n_nodes} nodes")
    for ax, values, label in ((ax1, material.E / 1e9, "E [GPa]"),
                              (ax2, np.log10(material.permeability), "log10 k [m^2]")):
        pc = ax.tripcolor(m.p[0], m.p[1], m.t.T, facecolors=values)
        fig.colorbar(pc, ax=ax, label=label, shrink=0.85)
        _draw_features(ax, scene, domain)
        ax.set_title(f"intact {label.split(' [')[0]}")
    for ax in (ax0, ax1, ax2):
        ax.set(aspect="equal", xlabel="x [m]", ylabel="y [m]")
    handles, labels = ax0.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=min(len(labels), 7), fontsize=9)
    _save(fig, Path(path))
    plt.close(fig)
