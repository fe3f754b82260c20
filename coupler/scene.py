r"""Scenes: TOML files (data only) turned into validated, frozen dataclasses in SI units.

A scene is read in three steps, and nothing is computed before the last one succeeds:

1. ``tomllib`` reads the file into plain tables;
2. overrides (``--set key.path=value``, values written in TOML) are merged into those
   tables, so an override goes through exactly the same checks as the file;
3. the tables are checked against the schema below and converted into :class:`Scene`.

Every leaf of the schema is declared once, on its dataclass field, by a small *spec*
(:class:`Quantity`, :class:`Integer`, :class:`Choice`, ...). The spec parses the raw value,
converts units with pint (numbers are SI; strings carry units: ``"10 GPa"``, ``"1 mD"``,
``"24 h"``, ``"0.6667 MPa/h"``) and checks the range. All problems of a scene are collected
and raised together as one :class:`SceneError`; each :class:`Issue` names the full key path
(``material.layers[1].E``), the value it got, and, for an unknown key, the closest valid key.

Sections (see ``scenes/*.toml`` for complete examples)
------------------------------------------------------
``domain`` (rectangle), ``mesh`` (size and refinement zones), ``material`` (base values,
``layers``, ``regions``, seeded ``noise``: k_τ = k(1 − τ_p s), E_τ = E(1 − τ_e s)),
``fluid``, ``fault`` (band of width δ), ``well`` (boundary segment or disc),
``boundaries.<name>`` (mechanics and flow condition by boundary name), ``load`` (normal
load on one boundary: traction or rigid plate), ``insitu_stress``, ``schedule``
(p̄ = min(p0 + r t, cap)), ``time``, ``initial``, ``mechanics``, ``flow``, ``coupling``
(:class:`coupler.CouplingSettings`), ``topology`` (for the topology controller) and
``output`` (fields, cadence, probes, figures, checkpoints).

Examples
--------
>>> raw = {"domain": {"width": 1, "height": "2 m"}, "mesh": {"size": 0.5},
...        "material": {"E": "10 GPa", "nu": 0.25, "alpha": 1, "biot_modulus": "inf",
...                     "permeability": "1 mD"},
...        "fluid": {"viscosity": "1 cP"}, "time": {"end": "1 h", "steps": 4},
...        "boundaries": {"bottom": {"mechanics": "fixed"}}}
>>> s = scene_from_dict(raw)
>>> s.material.E, s.material.permeability, s.time.end
(10000000000.0, 9.869233e-16, 3600.0)
>>> scene_from_dict({**raw, "fluid": {"viscosty": 1e-3}})
Traceback (most recent call last):
...
coupler.scene.SceneError: 2 problems in the scene:
  fluid.viscosty: unknown key; did you mean 'fluid.viscosity'? (got 0.001)
  fluid.viscosity: required key is missing (got <missing>)
"""

# ruff: noqa: RUF009 -- ``param(...)`` builds a ``dataclasses.field`` whose default is a frozen dataclass

from __future__ import annotations

import copy
import dataclasses
import difflib
import math
import re
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any, ClassVar

import pint

from .settings import CouplingSettings

__all__ = [
    "Boundary",
    "Coupling",
    "Fault",
    "Issue",
    "Layer",
    "Load",
    "Material",
    "MaterialRegion",
    "Noise",
    "Output",
    "Probe",
    "RefineZone",
    "Scene",
    "SceneError",
    "Topology",
    "Well",
    "apply_overrides",
    "load_scene",
    "parse_override",
    "scene_from_dict",
    "scene_to_dict",
    "units",
]

MISSING = dataclasses.MISSING
SIDES = ("left", "right", "bottom", "top")
FIELDS = ("pressure", "displacement", "mean_total_stress", "damage", "permeability")
PROBE_FIELDS = ("pressure", "displacement_x", "displacement_y", "mean_total_stress", "damage", "permeability")
_DARCY = 9.869233e-13  # 1 D in m^2


# ---------------------------------------------------------------------------------------
# Errors
# ---------------------------------------------------------------------------------------
class _Missing:
    def __repr__(self) -> str:
        return "<missing>"


_ABSENT = _Missing()


@dataclass(frozen=True)
class Issue:
    """One problem of a scene: full key path, the value found, and what is wrong."""

    path: str
    value: Any
    message: str

    def __str__(self) -> str:
        return f"{self.path}: {self.message} (got {_show(self.value)})"


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


class SceneError(ValueError):
    """A scene is invalid; ``issues`` lists every problem found, with key paths.

    >>> str(SceneError([Issue("time.steps", 0, "must be >= 1")]))
    'time.steps: must be >= 1 (got 0)'
    """

    def __init__(self, issues: Sequence[Issue]) -> None:
        self.issues = tuple(issues)
        if len(self.issues) == 1:
            text = str(self.issues[0])
        else:
            text = f"{len(self.issues)} problems in the scene:\n" + "\n".join(f"  {i}" for i in self.issues)
        super().__init__(text)


class _Issues(list):
    def add(self, path: str, value: Any, message: str) -> None:
        self.append(Issue(path, value, message))


# ---------------------------------------------------------------------------------------
# Units
# ---------------------------------------------------------------------------------------
@cache
def units() -> pint.UnitRegistry:
    """The unit registry of scenes: pint's defaults plus darcy-based permeability units.

    pint reads ``mD`` as milli-debye; permeability units are therefore defined explicitly.

    >>> float(units().Quantity("40 mD").to("m^2").magnitude)
    3.9476932e-14
    """
    ureg = pint.UnitRegistry()
    for name, scale in (("mD", 1e-3), ("uD", 1e-6), ("µD", 1e-6), ("nD", 1e-9)):
        ureg.define(f"{name} = {scale * _DARCY!r} m^2")
    return ureg


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


# ---------------------------------------------------------------------------------------
# Specs: how one leaf is parsed and checked
# ---------------------------------------------------------------------------------------
class Spec:
    """Parses one raw TOML value at ``path``; reports problems to ``issues``."""

    def parse(self, value: Any, path: str, issues: _Issues) -> Any:  # pragma: no cover - abstract
        raise NotImplementedError

    def dump(self, value: Any) -> Any:
        """Plain-data form of a parsed value (for summary.json and checkpoints)."""
        return value


@dataclass(frozen=True)
class Quantity(Spec):
    """A real number in ``unit``: a number (taken in ``unit``) or a string with units."""

    unit: str
    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    allow_inf: bool = False

    def parse(self, value: Any, path: str, issues: _Issues) -> float | None:
        x = self._to_float(value, path, issues)
        if x is None:
            return None
        if math.isnan(x) or (math.isinf(x) and not self.allow_inf):
            issues.add(path, value, "must be a finite number" + ("" if not self.allow_inf else " or inf"))
            return None
        if not math.isinf(x):
            return x if self._in_range(x, value, path, issues) else None
        return x if x > 0 else self._bad_inf(value, path, issues)

    def _bad_inf(self, value: Any, path: str, issues: _Issues) -> None:
        issues.add(path, value, "only +inf is allowed")

    def _to_float(self, value: Any, path: str, issues: _Issues) -> float | None:
        if _is_number(value):
            return float(value)
        if not isinstance(value, str):
            issues.add(path, value, f"expected a number in {self.unit} or a string with units")
            return None
        if value.strip().lower() in ("inf", "+inf", "infinity"):
            return math.inf
        try:
            q = units().Quantity(value)
        except Exception as exc:  # pint raises many types for garbage input
            issues.add(path, value, f"cannot read a quantity ({type(exc).__name__}); write e.g. '10 {self.unit}'")
            return None
        target = units().Quantity(1.0, self.unit)
        if q.unitless:
            if target.dimensionless:
                return float(q.magnitude)
            issues.add(path, value, f"a string needs a unit compatible with {self.unit} (plain numbers are SI)")
            return None
        try:
            return float(q.to(self.unit).magnitude)
        except pint.DimensionalityError:
            issues.add(path, value, f"unit is not compatible with {self.unit}")
            return None

    def _in_range(self, x: float, value: Any, path: str, issues: _Issues) -> bool:
        checks = ((self.gt, x > (self.gt or 0), ">"), (self.ge, x >= (self.ge or 0), ">="),
                  (self.lt, x < (self.lt or 0), "<"), (self.le, x <= (self.le or 0), "<="))
        bad = [f"{op} {bound:g}" for bound, ok, op in checks if bound is not None and not ok]
        if bad:
            unit = "" if self.unit in ("", "1") else f" {self.unit}"
            issues.add(path, value, f"out of range: must be {' and '.join(bad)}{unit}")
        return not bad

    def dump(self, value: Any) -> Any:
        if isinstance(value, float) and math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return value


def Number(**kw: Any) -> Quantity:
    """A dimensionless quantity."""
    return Quantity("", **kw)


@dataclass(frozen=True)
class Integer(Spec):
    """An integer within [ge, le]."""

    ge: int | None = None
    le: int | None = None

    def parse(self, value: Any, path: str, issues: _Issues) -> int | None:
        if isinstance(value, bool) or not isinstance(value, int):
            issues.add(path, value, "expected an integer")
            return None
        if (self.ge is not None and value < self.ge) or (self.le is not None and value > self.le):
            rng = " and ".join(s for s in (self.ge is not None and f">= {self.ge}",
                                           self.le is not None and f"<= {self.le}") if s)
            issues.add(path, value, f"out of range: must be {rng}")
            return None
        return value


@dataclass(frozen=True)
class Boolean(Spec):
    """true or false."""

    def parse(self, value: Any, path: str, issues: _Issues) -> bool | None:
        if not isinstance(value, bool):
            issues.add(path, value, "expected true or false")
            return None
        return value


@dataclass(frozen=True)
class Text(Spec):
    """A string, optionally matching a pattern."""

    pattern: str | None = None

    def parse(self, value: Any, path: str, issues: _Issues) -> str | None:
        if not isinstance(value, str):
            issues.add(path, value, "expected a string")
            return None
        if self.pattern is not None and not re.fullmatch(self.pattern, value):
            issues.add(path, value, f"must match {self.pattern}")
            return None
        return value


@dataclass(frozen=True)
class Choice(Spec):
    """One of a few strings; a near miss gets a suggestion."""

    options: tuple[str, ...]

    def parse(self, value: Any, path: str, issues: _Issues) -> str | None:
        if isinstance(value, str) and value in self.options:
            return value
        hint = _suggest(value, self.options) if isinstance(value, str) else None
        tail = f"; did you mean {hint!r}?" if hint else ""
        issues.add(path, value, f"allowed: {', '.join(map(repr, self.options))}{tail}")
        return None


@dataclass(frozen=True)
class ChoiceList(Spec):
    """A list of distinct choices."""

    options: tuple[str, ...]

    def parse(self, value: Any, path: str, issues: _Issues) -> tuple[str, ...] | None:
        if not isinstance(value, list):
            issues.add(path, value, f"expected a list of {', '.join(map(repr, self.options))}")
            return None
        n = len(issues)
        out = tuple(Choice(self.options).parse(v, f"{path}[{i}]", issues) for i, v in enumerate(value))
        if len(set(out)) != len(out) and len(issues) == n:
            issues.add(path, value, "entries must be distinct")
        return out if len(issues) == n else None

    def dump(self, value: Any) -> Any:
        return list(value)


@dataclass(frozen=True)
class Vector(Spec):
    """A point or vector: a list of ``n`` quantities in ``unit``."""

    unit: str
    n: int = 2

    def parse(self, value: Any, path: str, issues: _Issues) -> tuple[float, ...] | None:
        if not isinstance(value, list) or len(value) != self.n:
            issues.add(path, value, f"expected a list of {self.n} numbers in {self.unit}")
            return None
        n = len(issues)
        out = tuple(Quantity(self.unit).parse(v, f"{path}[{i}]", issues) for i, v in enumerate(value))
        return out if len(issues) == n else None

    def dump(self, value: Any) -> Any:
        return list(value)


@dataclass(frozen=True)
class QuantityList(Spec):
    """A list of quantities in ``unit`` (each checked like :class:`Quantity`)."""

    item: Quantity

    def parse(self, value: Any, path: str, issues: _Issues) -> tuple[float, ...] | None:
        if not isinstance(value, list):
            issues.add(path, value, f"expected a list of quantities in {self.item.unit}")
            return None
        n = len(issues)
        out = tuple(self.item.parse(v, f"{path}[{i}]", issues) for i, v in enumerate(value))
        return out if len(issues) == n else None

    def dump(self, value: Any) -> Any:
        return [self.item.dump(v) for v in value]


@dataclass(frozen=True)
class Segment(Spec):
    """Two points [[x0, y0], [x1, y1]] in metres."""

    def parse(self, value: Any, path: str, issues: _Issues) -> tuple[tuple[float, float], ...] | None:
        if not isinstance(value, list) or len(value) != 2:
            issues.add(path, value, "expected two points [[x0, y0], [x1, y1]] in m")
            return None
        n = len(issues)
        pts = tuple(Vector("m").parse(v, f"{path}[{i}]", issues) for i, v in enumerate(value))
        return pts if len(issues) == n else None

    def dump(self, value: Any) -> Any:
        return [list(p) for p in value]


@dataclass(frozen=True)
class Section(Spec):
    """A table parsed into the dataclass ``cls``."""

    cls: type

    def parse(self, value: Any, path: str, issues: _Issues) -> Any:
        return _load_table(self.cls, value, path, issues)

    def dump(self, value: Any) -> Any:
        return None if value is None else _dump_table(value)


@dataclass(frozen=True)
class Sections(Spec):
    """An array of tables, each parsed into ``cls``."""

    cls: type

    def parse(self, value: Any, path: str, issues: _Issues) -> tuple[Any, ...] | None:
        if not isinstance(value, list):
            issues.add(path, value, "expected an array of tables ([[...]])")
            return None
        n = len(issues)
        out = tuple(_load_table(self.cls, v, f"{path}[{i}]", issues) for i, v in enumerate(value))
        return out if len(issues) == n else None

    def dump(self, value: Any) -> Any:
        return [_dump_table(v) for v in value]


@dataclass(frozen=True)
class Named(Spec):
    """A table of named sub-tables (``[boundaries.top]``); each becomes ``cls(name=...)``."""

    cls: type

    def parse(self, value: Any, path: str, issues: _Issues) -> tuple[Any, ...] | None:
        if not isinstance(value, dict):
            issues.add(path, value, "expected a table of named tables")
            return None
        n = len(issues)
        out = []
        for name, sub in value.items():
            p = f"{path}.{name}"
            if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_\-]*", name):
                issues.add(p, name, "names use letters, digits, '_' and '-' and start with a letter")
                continue
            if isinstance(sub, dict):
                sub = {**sub, "name": name}
            out.append(_load_table(self.cls, sub, p, issues))
        return tuple(out) if len(issues) == n else None

    def dump(self, value: Any) -> Any:
        return {v.name: {k: x for k, x in _dump_table(v).items() if k != "name"} for v in value}


def param(spec: Spec, default: Any = MISSING, doc: str = "") -> Any:
    """A dataclass field carrying its spec (and docs) in the metadata."""
    meta = {"spec": spec, "doc": doc}
    if default is MISSING:
        return field(metadata=meta)
    if isinstance(default, list | dict):
        raise TypeError("param: use tuples, not mutable defaults")
    return field(default=default, metadata=meta)


# ---------------------------------------------------------------------------------------
# Generic table loading
# ---------------------------------------------------------------------------------------
def _specs(cls: type) -> dict[str, dataclasses.Field]:
    return {f.name: f for f in dataclasses.fields(cls) if "spec" in f.metadata}


def _suggest(key: str, options: Iterable[str]) -> str | None:
    options = list(options)
    lower = {o.lower(): o for o in options}
    hit = difflib.get_close_matches(key.lower(), list(lower), n=1, cutoff=0.6)
    return lower[hit[0]] if hit else None


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _unknown_key(path: str, key: str, value: Any, valid: Sequence[str], issues: _Issues) -> None:
    hint = _suggest(key, valid)
    if hint is not None:
        issues.add(_join(path, key), value, f"unknown key; did you mean {_join(path, hint)!r}?")
    else:
        issues.add(_join(path, key), value, f"unknown key; valid keys here: {', '.join(valid)}")


def _load_table(cls: type, raw: Any, path: str, issues: _Issues) -> Any:
    """Parse ``raw`` into ``cls``; ``None`` (and issues) when anything is wrong."""
    if not isinstance(raw, dict):
        issues.add(path or "<scene>", raw, "expected a table")
        return None
    specs = _specs(cls)
    n = len(issues)
    for key, value in raw.items():
        if key not in specs:
            valid = [k for k in specs if not (k == "name" and getattr(cls, "_named", False))]
            _unknown_key(path, key, value, valid, issues)
    kwargs: dict[str, Any] = {}
    for name, f in specs.items():
        if name in raw:
            kwargs[name] = f.metadata["spec"].parse(raw[name], _join(path, name), issues)
        elif f.default is MISSING:
            issues.add(_join(path, name), _ABSENT, "required key is missing")
    if len(issues) > n:
        return None
    obj = cls(**kwargs)
    check = getattr(obj, "check", None)
    if check is not None:
        check(path, issues)
    return obj if len(issues) == n else None


def _dump_table(obj: Any) -> dict[str, Any]:
    """Plain data of a parsed table; unset optional keys (None) are left out."""
    out = {}
    for name, f in _specs(type(obj)).items():
        value = getattr(obj, name)
        if value is not None:
            out[name] = f.metadata["spec"].dump(value)
    return out


# ---------------------------------------------------------------------------------------
# Shapes (used by refinement zones and material regions)
# ---------------------------------------------------------------------------------------
SHAPE_KEYS = {
    "box": ("x_min", "x_max", "y_min", "y_max"),
    "disc": ("center", "radius"),
    "band": ("center", "length", "width", "angle"),
    "fault": ("margin",),
}


@dataclass(frozen=True, kw_only=True)
class _Shape:
    """Flat description of a region of the plane.

    ``box``: x_min ≤ x ≤ x_max, y_min ≤ y ≤ y_max (missing bounds are open);
    ``disc``: |x − center| ≤ radius; ``band``: rotated rectangle (center, length, width,
    angle in degrees from the x axis); ``fault``: the fault band grown by ``margin``.
    """

    shape: str = param(Choice(tuple(SHAPE_KEYS)), doc="box | disc | band | fault")
    x_min: float | None = param(Quantity("m"), None, "[m]")
    x_max: float | None = param(Quantity("m"), None, "[m]")
    y_min: float | None = param(Quantity("m"), None, "[m]")
    y_max: float | None = param(Quantity("m"), None, "[m]")
    center: tuple[float, float] | None = param(Vector("m"), None, "[m]")
    radius: float | None = param(Quantity("m", gt=0), None, "[m]")
    length: float | None = param(Quantity("m", gt=0), None, "[m]")
    width: float | None = param(Quantity("m", gt=0), None, "[m]")
    angle: float | None = param(Quantity("degree"), None, "[degree]")
    margin: float | None = param(Quantity("m", ge=0), None, "[m]")

    _allowed_shapes: tuple[str, ...] = field(default=tuple(SHAPE_KEYS), repr=False, compare=False)

    def check(self, path: str, issues: _Issues) -> None:
        if self.shape not in self._allowed_shapes:
            issues.add(_join(path, "shape"), self.shape,
                       f"not allowed here; allowed: {', '.join(map(repr, self._allowed_shapes))}")
            return
        keys = SHAPE_KEYS[self.shape]
        for k in {k for ks in SHAPE_KEYS.values() for k in ks} - set(keys):
            if getattr(self, k) is not None:
                issues.add(_join(path, k), getattr(self, k),
                           f"not used by shape {self.shape!r} (it uses {', '.join(keys)})")
        required = {"disc": keys, "band": keys, "box": (), "fault": ()}[self.shape]
        for k in required:
            if getattr(self, k) is None:
                issues.add(_join(path, k), _ABSENT, f"required by shape {self.shape!r}")
        for lo, hi in (("x_min", "x_max"), ("y_min", "y_max")):
            a, b = getattr(self, lo), getattr(self, hi)
            if a is not None and b is not None and not a < b:
                issues.add(_join(path, hi), b, f"must be > {lo} = {a!r}")


@dataclass(frozen=True, kw_only=True)
class RefineZone(_Shape):
    """Cells in the shape are refined until their longest edge is ≤ ``size``."""

    size: float = param(Quantity("m", gt=0), doc="target longest edge in the zone [m]")


_MATERIAL_OVERRIDES = ("E", "nu", "alpha", "biot_modulus", "permeability")


@dataclass(frozen=True, kw_only=True)
class _Overrides:
    """Material values that replace the base values inside a layer or region (None: keep)."""

    E: float | None = param(Quantity("Pa", gt=0), None, "Young's modulus [Pa]")
    nu: float | None = param(Number(gt=0, lt=0.5), None, "Poisson ratio [-]")
    alpha: float | None = param(Number(ge=0, le=1), None, "Biot–Willis coefficient [-]")
    biot_modulus: float | None = param(Quantity("Pa", gt=0, allow_inf=True), None, "Biot modulus M [Pa]")
    permeability: float | None = param(Quantity("m^2", gt=0), None, "intrinsic permeability [m^2]")

    def overrides(self) -> dict[str, float]:
        return {k: getattr(self, k) for k in _MATERIAL_OVERRIDES if getattr(self, k) is not None}


@dataclass(frozen=True, kw_only=True)
class Layer(_Overrides):
    """A horizontal layer y_min ≤ y < y_max (cell centroids) with its own material values."""

    name: str = param(Text(r"[A-Za-z_][A-Za-z0-9_\-]*"), doc="region name")
    y_min: float | None = param(Quantity("m"), None, "lower bound [m] (None: unbounded)")
    y_max: float | None = param(Quantity("m"), None, "upper bound [m] (None: unbounded)")

    def check(self, path: str, issues: _Issues) -> None:
        if self.y_min is not None and self.y_max is not None and not self.y_min < self.y_max:
            issues.add(_join(path, "y_max"), self.y_max, f"must be > y_min = {self.y_min!r}")


@dataclass(frozen=True, kw_only=True)
class MaterialRegion(_Shape, _Overrides):
    """A named region (box, disc or band) with its own material values."""

    name: str = param(Text(r"[A-Za-z_][A-Za-z0-9_\-]*"), doc="region name")
    _allowed_shapes: tuple[str, ...] = field(default=("box", "disc", "band"), repr=False, compare=False)


@dataclass(frozen=True, kw_only=True)
class Noise:
    """Seeded per-cell noise s ~ U(0, amplitude): k_τ = k(1 − τ_p s), E_τ = E(1 − τ_e s)."""

    seed: int = param(Integer(ge=0), doc="random seed")
    tau_p: float = param(Number(ge=0), 0.0, "permeability noise factor τ_p [-]")
    tau_e: float = param(Number(ge=0), 0.0, "stiffness noise factor τ_e [-]")
    amplitude: float = param(Number(gt=0, le=1), 1.0, "upper bound of s [-]")

    def check(self, path: str, issues: _Issues) -> None:
        for k in ("tau_p", "tau_e"):
            if getattr(self, k) * self.amplitude >= 1.0:
                issues.add(_join(path, k), getattr(self, k),
                           f"{k}·amplitude = {getattr(self, k) * self.amplitude:g} must be < 1 "
                           f"(else a property can become ≤ 0); lower {path}.amplitude")


@dataclass(frozen=True, kw_only=True)
class Material:
    """Intact rock: base values, then layers, then regions (later entries win), then noise."""

    E: float = param(Quantity("Pa", gt=0), doc="Young's modulus [Pa]")
    nu: float = param(Number(gt=0, lt=0.5), doc="Poisson ratio [-], 0 < ν < 0.5")
    alpha: float = param(Number(ge=0, le=1), doc="Biot–Willis coefficient [-], 0 ≤ α ≤ 1")
    biot_modulus: float = param(Quantity("Pa", gt=0, allow_inf=True), doc="Biot modulus M [Pa]; inf allowed")
    permeability: float = param(Quantity("m^2", gt=0), doc="intrinsic permeability k [m^2]")
    layers: tuple[Layer, ...] = param(Sections(Layer), ())
    regions: tuple[MaterialRegion, ...] = param(Sections(MaterialRegion), ())
    noise: Noise | None = param(Section(Noise), None)

    def check(self, path: str, issues: _Issues) -> None:
        names = [x.name for x in (*self.layers, *self.regions)]
        for reserved in ("fault", "well"):
            if reserved in names:
                issues.add(_join(path, "regions"), reserved, f"region name {reserved!r} is reserved")
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            issues.add(_join(path, "layers"), dup, "layer and region names must be unique")
        if self.alpha == 0 and math.isinf(self.biot_modulus):
            issues.add(_join(path, "biot_modulus"), self.biot_modulus,
                       "alpha = 0 with biot_modulus = inf leaves the pressure undefined")


# ---------------------------------------------------------------------------------------
# Sections
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class DomainSpec:
    """The rectangle [x0, x0 + width] × [y0, y0 + height]; sides left/right/bottom/top."""

    width: float = param(Quantity("m", gt=0), doc="[m]")
    height: float = param(Quantity("m", gt=0), doc="[m]")
    origin: tuple[float, float] = param(Vector("m"), (0.0, 0.0), "lower-left corner [m]")

    def contains(self, x: float, y: float, tol: float = 1e-9) -> bool:
        x0, y0 = self.origin
        t = tol * max(self.width, self.height)
        return x0 - t <= x <= x0 + self.width + t and y0 - t <= y <= y0 + self.height + t

    def on_boundary(self, x: float, y: float, tol: float = 1e-9) -> bool:
        x0, y0 = self.origin
        t = tol * max(self.width, self.height)
        near = min(abs(x - x0), abs(x - x0 - self.width), abs(y - y0), abs(y - y0 - self.height))
        return self.contains(x, y, tol) and near <= t


@dataclass(frozen=True, kw_only=True)
class MeshSpec:
    """Structured triangles of target ``size`` with local refinement zones."""

    size: float = param(Quantity("m", gt=0), doc="target element size [m]")
    refine: tuple[RefineZone, ...] = param(Sections(RefineZone), ())


@dataclass(frozen=True, kw_only=True)
class Fluid:
    """Pore fluid."""

    viscosity: float = param(Quantity("Pa*s", gt=0), doc="dynamic viscosity μ_f [Pa s]")


@dataclass(frozen=True, kw_only=True)
class Fault:
    """Pre-existing geological fault: a band of length h and width δ (region ``fault``).

    ``shape`` decides which cells are in it (:func:`coupler.build.fault_predicate`), for the
    refinement zones, the damaged band and the topology controller alike.

    Its cells start damaged: stiffness ρ0·C, Biot α_f and permeability γ_f·k, with ρ0, α_f
    and γ_f from the ``topology`` section.
    """

    center: tuple[float, float] = param(Vector("m"), doc="band centre [m]")
    length: float = param(Quantity("m", gt=0), doc="h [m]")
    width: float = param(Quantity("m", gt=0), doc="δ [m]")
    angle: float = param(Quantity("degree"), 0.0, "from the x axis, counter-clockwise [degree]")
    shape: str = param(Choice(("stadium", "rectangle")), "stadium",
                       "band ends: rounded (within δ/2 of the segment; mesh-converged p_c) or square; "
                       "one definition for the region `fault`, its refinement zones and the initial damage")


@dataclass(frozen=True, kw_only=True)
class Well:
    """The pressurised well: a boundary segment (boundary ``well``) or a disc (region ``well``)."""

    segment: tuple[tuple[float, float], tuple[float, float]] | None = param(
        Segment(), None, "[[x0, y0], [x1, y1]] on the domain boundary [m]")
    center: tuple[float, float] | None = param(Vector("m"), None, "disc centre [m]")
    radius: float | None = param(Quantity("m", gt=0), None, "disc radius [m]")

    @property
    def kind(self) -> str:
        return "segment" if self.segment is not None else "disc"

    def check(self, path: str, issues: _Issues) -> None:
        disc = self.center is not None or self.radius is not None
        if (self.segment is None) == (not disc):
            issues.add(path or "well", _ABSENT if self.segment is None else self.segment,
                       "give either 'segment' or 'center' and 'radius'")
        elif disc and (self.center is None or self.radius is None):
            k = "center" if self.center is None else "radius"
            issues.add(_join(path, k), _ABSENT, "a disc well needs both 'center' and 'radius'")


@dataclass(frozen=True, kw_only=True)
class Boundary:
    """Conditions on one named boundary (default: traction-free and no flow).

    ``mechanics``: ``free``; ``fixed`` (``value`` on ``components``); ``roller`` (u·n = 0);
    ``traction`` (vector ``traction``, tension positive). ``flow``: ``no_flow`` or
    ``drained`` (p = 0).
    """

    _named: ClassVar[bool] = True
    name: str = param(Text())
    mechanics: str = param(Choice(("free", "fixed", "roller", "traction")), "free")
    flow: str = param(Choice(("no_flow", "drained")), "no_flow")
    value: tuple[float, float] = param(Vector("m"), (0.0, 0.0), "prescribed displacement [m]")
    components: tuple[str, ...] = param(ChoiceList(("x", "y")), ("x", "y"))
    traction: tuple[float, float] | None = param(Vector("Pa"), None, "(t_x, t_y) [Pa]")

    def check(self, path: str, issues: _Issues) -> None:
        if (self.mechanics == "traction") != (self.traction is not None):
            issues.add(_join(path, "traction"), _ABSENT if self.traction is None else self.traction,
                       "needed exactly when mechanics = 'traction'")
        if self.mechanics == "fixed" and not self.components:
            issues.add(_join(path, "components"), [], "list at least one of 'x', 'y'")
        if self.mechanics != "fixed" and (self.value != (0.0, 0.0) or self.components != ("x", "y")):
            issues.add(_join(path, "mechanics"), self.mechanics, "'value'/'components' need mechanics = 'fixed'")


@dataclass(frozen=True, kw_only=True)
class Load:
    """A compressive normal load on one boundary: uniform ``traction`` or a rigid plate ``force``."""

    boundary: str = param(Text(), "top", "name of the loaded boundary")
    traction: float | None = param(Quantity("Pa", ge=0), None, "magnitude of the compressive traction [Pa]")
    force: float | None = param(Quantity("N/m", ge=0), None, "compressive plate force per thickness [N/m]")

    def check(self, path: str, issues: _Issues) -> None:
        if (self.traction is None) == (self.force is None):
            issues.add(path or "load", _ABSENT if self.traction is None else (self.traction, self.force),
                       "give exactly one of 'traction' and 'force'")


@dataclass(frozen=True)
class BooleanOr(Spec):
    """true, false, or one of a few strings."""

    options: tuple[str, ...]

    def parse(self, value: Any, path: str, issues: _Issues) -> bool | str | None:
        if isinstance(value, bool) or value in self.options:
            return value
        issues.add(path, value, f"allowed: true, false, {', '.join(map(repr, self.options))}")
        return None


@dataclass(frozen=True, kw_only=True)
class InsituStress:
    """In-situ stress σ0 [Pa], tension positive (a compressive 3.5 MPa is −3.5e6)."""

    sxx: float = param(Quantity("Pa"), 0.0)
    syy: float = param(Quantity("Pa"), 0.0)
    sxy: float = param(Quantity("Pa"), 0.0)
    szz: float = param(Quantity("Pa"), 0.0)
    follows_damage: bool | str = param(BooleanOr(("open",)), False,
                                       "damaged cells carry ρσ0 (true), σ0 (false), or ρσ0 only while "
                                       "open ('open', topology/contact.py)")


@dataclass(frozen=True, kw_only=True)
class Schedule:
    """Well pressure p̄(t) = min(p0 + rate·t, cap)."""

    p0: float = param(Quantity("Pa"), 0.0, "[Pa]")
    rate: float = param(Quantity("Pa/s"), 0.0, "[Pa/s]")
    cap: float = param(Quantity("Pa", allow_inf=True), math.inf, "[Pa]")


_ADAPTIVE_DEFAULTS = {"accuracy": 1e-3, "coupling_fraction": 0.1}
_ADAPTIVE_KEYS = ("accuracy", "dt_min", "dt_max", "event_dt", "pressure_scale", "coupling_fraction")


@dataclass(frozen=True, kw_only=True)
class Time:
    """Uniform steps dt = end / steps from t = 0, or error-controlled steps (``adaptive``).

    With ``adaptive = true`` the backward-Euler error estimate of :mod:`coupler.adaptive`
    chooses the steps: ``accuracy`` is the accepted local error per step relative to
    ``pressure_scale`` and sets both the step-size control and the coupling tolerance
    (``coupling_fraction`` × the predicted local error, never below ``coupling.rel_tol``);
    ``end / steps`` is the first step, ``dt_min``/``dt_max`` bound the steps and a topology
    event is crossed by a step of ``event_dt``.
    """

    end: float = param(Quantity("s", gt=0), doc="end time [s]")
    steps: int = param(Integer(ge=1, le=10_000_000), doc="number of time steps (adaptive: end/steps is the first)")
    # the adaptive keys default to None so that the resolved scene of a uniform run (summary.json,
    # checkpoints of earlier versions) is unchanged; the properties below give the defaults
    adaptive: bool | None = param(Boolean(), None, "error-controlled steps instead of uniform ones (default false)")
    accuracy: float | None = param(Number(gt=0, lt=0.5), None,
                                   "accepted local time error per step, relative to pressure_scale [-]; "
                                   "default 1e-3")
    dt_min: float | None = param(Quantity("s", gt=0), None, "smallest step [s]; default 1e-6·end")
    dt_max: float | None = param(Quantity("s", gt=0), None, "largest step [s]; default end")
    event_dt: float | None = param(Quantity("s", gt=0), None,
                                   "step across a nucleation event [s]; default accuracy·pressure_scale/|rate|")
    pressure_scale: float | None = param(Quantity("Pa", gt=0), None,
                                         "p_ref of the relative error [Pa]; default |p̄(end)|, else max |p| "
                                         "after the first step")
    coupling_fraction: float | None = param(Number(gt=0, le=1), None,
                                            "coupling rel_tol = this × the predicted local time error [-]; "
                                            "default 0.1")

    @property
    def dt(self) -> float:
        return self.end / self.steps

    @property
    def target(self) -> float:
        """accuracy or its default 1e-3 [-]."""
        return self.accuracy if self.accuracy is not None else _ADAPTIVE_DEFAULTS["accuracy"]

    @property
    def fraction(self) -> float:
        """coupling_fraction or its default 0.1 [-]."""
        return self.coupling_fraction if self.coupling_fraction is not None else _ADAPTIVE_DEFAULTS["coupling_fraction"]

    @property
    def step_min(self) -> float:
        """dt_min or its default 1e-6·end [s]."""
        return self.dt_min if self.dt_min is not None else 1e-6 * self.end

    @property
    def step_max(self) -> float:
        """dt_max or its default end [s]."""
        return self.dt_max if self.dt_max is not None else self.end

    def check(self, path: str, issues: _Issues) -> None:
        if not self.adaptive:
            for k in _ADAPTIVE_KEYS:
                v = getattr(self, k)
                if v is not None:
                    issues.add(_join(path, k), v, f"has no effect unless {_join(path, 'adaptive')} = true")
            return
        lo, hi = self.step_min, self.step_max
        if not lo < self.end:
            issues.add(_join(path, "dt_min"), lo, f"out of range: must be < {_join(path, 'end')} = {self.end:g} s")
        if not lo <= hi:
            issues.add(_join(path, "dt_max"), hi, f"out of range: must be >= {_join(path, 'dt_min')} = {lo:g} s")
        if self.event_dt is not None and not lo <= self.event_dt <= hi:
            issues.add(_join(path, "event_dt"), self.event_dt,
                       f"out of range: must be in [dt_min, dt_max] = [{lo:g}, {hi:g}] s")


@dataclass(frozen=True, kw_only=True)
class Initial:
    """Initial state."""

    pressure: float = param(Quantity("Pa"), 0.0, "uniform initial pore pressure [Pa]")


@dataclass(frozen=True, kw_only=True)
class Mechanics:
    """Mechanics discretisation."""

    element: str = param(Choice(("P1", "P2")), "P1")
    equilibrate_at_start: bool = param(Boolean(), False, "solve equilibrium at t = 0 with the initial pressure")


@dataclass(frozen=True, kw_only=True)
class Flow:
    """Flow discretisation and fixed-stress stabilisation (see :class:`components.flow.FlowParams`)."""

    stabilisation: str = param(Choice(("cellwise", "global")), "cellwise")
    stabilisation_scale: float = param(Number(ge=0), 1.0)
    bulk_modulus: str = param(Choice(("3d", "2d", "oedometric")), "3d")
    pressure_stabilisation: float = param(Number(ge=0), 0.0)
    stress_exchange: str = param(
        Choice(("auto", "cell_mean", "vertices")), "auto",
        "σ̄ the split exchanges: 'vertices' (linear in the cell, exact for P2 mechanics), 'cell_mean'"
        " (exact for P1); 'auto' = vertices with mechanics.element = 'P2'")


_CS = CouplingSettings()


@dataclass(frozen=True, kw_only=True)
class Coupling:
    """Maps one to one onto :class:`coupler.CouplingSettings` (same names, same defaults)."""

    scheme: str = param(Choice(("fixed_stress", "fixed_strain", "drained", "undrained", "monolithic")), _CS.scheme)
    rel_tol: float = param(Number(ge=0), _CS.rel_tol)
    abs_tol_pressure: float = param(Quantity("Pa", ge=0), _CS.abs_tol_pressure, "[Pa]")
    abs_tol_stress: float = param(Quantity("Pa", ge=0), _CS.abs_tol_stress, "[Pa]")
    max_iterations: int = param(Integer(ge=1, le=100000), _CS.max_iterations)
    acceleration: str = param(Choice(("none", "aitken", "anderson")), _CS.acceleration)
    anderson_depth: int = param(Integer(ge=1, le=100), _CS.anderson_depth)
    reuse: int = param(Integer(ge=0, le=100), _CS.reuse)
    relaxation: float = param(Number(gt=0, le=2), _CS.relaxation)
    divergence_factor: float = param(Number(gt=1), _CS.divergence_factor)
    iterate: str = param(Choice(("stacked", "pressure")), _CS.iterate,
                         "fixed-point iterate the acceleration works on: p and σ̄ stacked, or p alone")
    block_solver: str = param(Choice(("auto", "superlu", "cholmod")), _CS.block_solver,
                              "monolithic block factorisation: SuperLU LU, CHOLMOD LDLᵀ with low-rank "
                              "updates (needs scikit-sparse), or auto (CHOLMOD when installed)")

    def settings(self) -> CouplingSettings:
        return CouplingSettings(**{k: getattr(self, k) for k in _specs(Coupling)})

    def check(self, path: str, issues: _Issues) -> None:
        if self.rel_tol == 0 and self.abs_tol_pressure == 0:
            issues.add(_join(path, "rel_tol"), 0.0, "rel_tol and abs_tol_pressure cannot both be 0")
            return
        try:
            self.settings()
        except ValueError as exc:  # pragma: no cover - every rule is mirrored above
            issues.add(path, _dump_table(self), str(exc))


@dataclass(frozen=True, kw_only=True)
class TopologyRefinement:
    """Crack-tip refinement by the topology controller (conforming red-green-blue).

    When a cell coarser than ``size`` lies within ``trigger`` of a cell about to be nucleated,
    cells within ``radius`` of those cells and of a straight track of length ``ahead`` ahead of
    each tip are refined until their longest edge is ≤ ``size``. Defaults (None) are the
    controller's: size δ/4, radius 2.5d, ahead 10d, trigger 1.5d. ``direction`` says where the
    track points (``damage``: away from the damage behind the tip; ``candidates``: toward the
    candidate cells D_T F < 0 ahead of it); ``candidates`` also refines around the candidate cells
    within that distance of the tip.
    """

    enabled: bool = param(Boolean(), False)
    size: float | None = param(Quantity("m", gt=0), None, "target longest edge near the tip [m]")
    radius: float | None = param(Quantity("m", gt=0), None, "refinement radius [m]")
    ahead: float | None = param(Quantity("m", gt=0), None, "length of the refined track ahead of each tip [m]")
    trigger: float | None = param(Quantity("m", gt=0), None, "refine when coarse cells lie this close [m]")
    max_cells: int = param(Integer(ge=1), 2_000_000, "never refine beyond this many cells")
    direction: str = param(Choice(("damage", "candidates")), "damage",  # topology.controller.TRACK_DIRECTIONS
                           "track direction: from the damage behind the tip, or toward the candidates D_T F < 0")
    candidates: float | None = param(Quantity("m", gt=0), None,
                                     "also refine around the candidate cells D_T F < 0 this close to the tip [m]")


@dataclass(frozen=True, kw_only=True)
class Topology:
    """Damage nucleation by the topological derivative (read by ``topology.build_controller``).

    ``rho0``, ``alpha_f`` and ``permeability_contrast`` (or ``permeability_f``) describe
    damaged material; they are also the properties of the pre-existing fault band, with or
    without the controller. The band width δ of new damage is ``delta`` or ``fault.width``.
    """

    enabled: bool = param(Boolean(), False)
    fracture_energy: float | None = param(Quantity("J/m^2", gt=0), None, "Griffith G_c [J/m^2]")
    rho0: float = param(Number(gt=0, lt=1), 1e-5, "damaged/intact stiffness ratio ρ0 [-]")
    alpha_f: float = param(Number(ge=0, le=1), 1.0, "Biot coefficient α_f of damaged material [-]")
    permeability_contrast: float = param(Number(ge=1), 1e3, "γ_f = k_f/k of damaged material [-]")
    permeability_f: float | None = param(Quantity("m^2", gt=0), None, "k_f [m^2]; overrides the contrast")
    delta: float | None = param(Quantity("m", gt=0), None, "band width δ [m]; default fault.width")
    inclusion_diameter: float | None = param(Quantity("m", gt=0), None, "d [m]; default δ")
    nucleation_fraction: float = param(Number(gt=0), 1.0, "|ω^β| per nucleation as a fraction of πd²/4 [-]")
    max_inner_iterations: int = param(Integer(ge=1), 400, "cap on nucleations per coupling step")
    on_unsettled: str = param(Choice(("continue", "stop")), "continue",  # topology.controller.ON_UNSETTLED
                              "a step that ends at the cap with |ω*| ≥ A_n left: continue the run, or stop it")
    per_front: bool = param(Boolean(), True,
                            "one inclusion per connected part of ω* that alone reaches A_n (true), or one "
                            "inclusion over all of ω* per iteration as in seed eq. (44) (false)")
    calibration: float | None = param(Number(gt=0), None,
                                      "c in κ_δ = c·G_c/δ [-]; default: the Griffith calibration (docs/topology.md)")
    unilateral: bool | None = param(Boolean(), None,
                                    "no nucleation where tr e ≤ 0; default: on when damage sheds compressive σ0")
    insitu_in_derivative: bool = param(Boolean(), False,
                                       "the inclusion sheds σ0 in D_T (physics.md §1.3b) instead of seed eq. (39)")
    refinement: TopologyRefinement = param(Section(TopologyRefinement), TopologyRefinement())
    contact_law: str = param(Choice(("binary", "gap")), "binary",  # topology.contact.CONTACT_LAWS
                             "damaged cells under insitu_stress.follows_damage = 'open': 'binary' (open "
                             "cells ρ0·C) or 'gap' (a smeared crack whose normal opens, topology/contact.py)")

    def check(self, path: str, issues: _Issues) -> None:
        if self.enabled and self.fracture_energy is None:
            issues.add(_join(path, "fracture_energy"), _ABSENT, "required when topology.enabled = true")


@dataclass(frozen=True, kw_only=True)
class Probe:
    """A point probe: ``field`` at ``at`` = (x, y) [m]."""

    _named: ClassVar[bool] = True
    name: str = param(Text())
    field: str = param(Choice(PROBE_FIELDS))
    at: tuple[float, float] = param(Vector("m"), doc="[m]")


@dataclass(frozen=True, kw_only=True)
class Output:
    """What is written to the output directory, and how often."""

    fields: tuple[str, ...] = param(ChoiceList(FIELDS), FIELDS, "fields in the VTU series")
    every: int = param(Integer(ge=1), 1, "output every N steps (and always the last)")
    checkpoint_every: int = param(Integer(ge=0), 10, "checkpoint every N steps (0: never)")
    vtu: bool = param(Boolean(), True, "write the VTU series and fields.pvd")
    figures: bool = param(Boolean(), True, "write figures/*.png at the end (maps need vtu = true)")
    figure_times: tuple[float, ...] = param(QuantityList(Quantity("s", ge=0)), (), "map times [s]; default: end")
    interval: float | None = param(Quantity("s", gt=0), None,
                                   "adaptive steps only: output at every multiple of this [s], landed exactly")
    probes: tuple[Probe, ...] = param(Named(Probe), ())


@dataclass(frozen=True, kw_only=True)
class Scene:
    """A complete, validated scene (SI units throughout)."""

    name: str = param(Text(), "")
    description: str = param(Text(), "")
    domain: DomainSpec = param(Section(DomainSpec))
    mesh: MeshSpec = param(Section(MeshSpec))
    material: Material = param(Section(Material))
    fluid: Fluid = param(Section(Fluid))
    time: Time = param(Section(Time))
    fault: Fault | None = param(Section(Fault), None)
    well: Well | None = param(Section(Well), None)
    boundaries: tuple[Boundary, ...] = param(Named(Boundary), ())
    load: Load | None = param(Section(Load), None)
    insitu_stress: InsituStress = param(Section(InsituStress), InsituStress())
    schedule: Schedule = param(Section(Schedule), Schedule())
    initial: Initial = param(Section(Initial), Initial())
    mechanics: Mechanics = param(Section(Mechanics), Mechanics())
    flow: Flow = param(Section(Flow), Flow())
    coupling: Coupling = param(Section(Coupling), Coupling())
    topology: Topology = param(Section(Topology), Topology())
    output: Output = param(Section(Output), Output())

    def boundary(self, name: str) -> Boundary:
        """Conditions of a named boundary (defaults when not listed)."""
        for b in self.boundaries:
            if b.name == name:
                return b
        return Boundary(name=name)

    @property
    def boundary_names(self) -> tuple[str, ...]:
        """Named boundaries of the domain: the four sides, plus ``well`` for a segment well."""
        return SIDES + (("well",) if self.well is not None and self.well.kind == "segment" else ())

    def check(self, path: str, issues: _Issues) -> None:
        self._check_boundaries(issues)
        self._check_geometry(issues)
        self._check_consistency(issues)

    def _check_boundaries(self, issues: _Issues) -> None:
        names = self.boundary_names
        for b in self.boundaries:
            if b.name not in names:
                _unknown_boundary(f"boundaries.{b.name}", b.name, names, issues)
        if self.load is not None:
            if self.load.boundary not in SIDES:
                _unknown_boundary("load.boundary", self.load.boundary, SIDES, issues)
            elif self.boundary(self.load.boundary).mechanics != "free":
                issues.add(f"boundaries.{self.load.boundary}.mechanics", self.boundary(self.load.boundary).mechanics,
                           f"boundary {self.load.boundary!r} carries load.*; its mechanics must be 'free'")
        held = [b for b in self.boundaries if b.mechanics in ("fixed", "roller")]
        if not held and (self.load is None or self.load.force is None):
            issues.add("boundaries", [b.name for b in self.boundaries],
                       "no boundary is 'fixed' or 'roller': the mechanics has rigid-body modes")

    def _check_geometry(self, issues: _Issues) -> None:
        d = self.domain
        if self.fault is not None and not d.contains(*self.fault.center):
            issues.add("fault.center", list(self.fault.center), "must lie inside the domain")
        for i, z in enumerate(self.mesh.refine):
            if z.shape == "fault" and self.fault is None:
                issues.add(f"mesh.refine[{i}].shape", z.shape, "needs a [fault] section")
        w = self.well
        if w is not None and w.kind == "segment":
            for i, pt in enumerate(w.segment):
                if not d.on_boundary(*pt):
                    issues.add(f"well.segment[{i}]", list(pt), "must lie on the domain boundary")
        elif w is not None and not d.contains(*w.center):
            issues.add("well.center", list(w.center), "must lie inside the domain")
        for p in self.output.probes:
            if not d.contains(*p.at):
                issues.add(f"output.probes.{p.name}.at", list(p.at), "must lie inside the domain")

    def _check_consistency(self, issues: _Issues) -> None:
        if self.output.interval is not None and not self.time.adaptive:
            issues.add("output.interval", self.output.interval,
                       "needs time.adaptive = true (uniform steps use output.every)")
        if self.topology.enabled and self.fault is None and self.topology.delta is None:
            issues.add("topology.delta", _ABSENT, "topology.enabled needs a [fault] section or topology.delta (δ)")
        if self.coupling.scheme == "undrained" and math.isinf(self.material.biot_modulus):
            issues.add("coupling.scheme", "undrained", "needs a finite material.biot_modulus")
        if self.topology.enabled and self.topology.contact_law == "gap":
            if self.insitu_stress.follows_damage != "open":
                issues.add("topology.contact_law", "gap", "needs insitu_stress.follows_damage = 'open' "
                           "(the contact rule runs only there)")
            if self.topology.alpha_f != 1.0:
                issues.add("topology.alpha_f", self.topology.alpha_f, "must be 1 with topology.contact_law = "
                           "'gap' (the crack faces carry the whole fluid pressure)")
            if self.mechanics.element != "P1":
                issues.add("mechanics.element", self.mechanics.element,
                           "must be 'P1' with topology.contact_law = 'gap'")
        if self.flow.stress_exchange == "vertices" and self.mechanics.element != "P2":
            issues.add("flow.stress_exchange", "vertices",
                       "needs mechanics.element = 'P2' (P1 mechanics outputs cell means only; use 'cell_mean')")
        if self.well is not None and self.boundary("well").flow == "drained":
            issues.add("boundaries.well.flow", "drained", "the well boundary has the schedule pressure")


def _unknown_boundary(path: str, name: str, names: Sequence[str], issues: _Issues) -> None:
    hint = _suggest(name, names)
    tail = f"; did you mean {hint!r}?" if hint else ""
    issues.add(path, name, f"unknown boundary; named boundaries are {', '.join(names)}{tail}")


# ---------------------------------------------------------------------------------------
# Overrides
# ---------------------------------------------------------------------------------------
_KEY = re.compile(r"([A-Za-z_][A-Za-z0-9_\-]*)((?:\[\d+\])*)")


def _split_path(path: str) -> list[str | int]:
    """``a.b[1].c`` → ['a', 'b', 1, 'c']."""
    parts: list[str | int] = []
    for chunk in path.split("."):
        m = _KEY.fullmatch(chunk)
        if m is None:
            raise SceneError([Issue(path, path, "not a key path (use letters, digits, '_', '.', [index])")])
        parts.append(m.group(1))
        parts += [int(i) for i in re.findall(r"\[(\d+)\]", m.group(2))]
    return parts


def parse_override(text: str) -> tuple[str, Any]:
    """``"key.path=value"`` → (path, value); the value is TOML, else a plain string.

    >>> parse_override("material.biot_modulus=inf")
    ('material.biot_modulus', inf)
    >>> parse_override("material.E=10 GPa")
    ('material.E', '10 GPa')
    >>> parse_override("output.fields=['pressure']")
    ('output.fields', ['pressure'])
    """
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise SceneError([Issue("--set", text, "expected key.path=value")])
    _split_path(key)
    value = value.strip()
    try:
        return key, tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        return key, value


def apply_overrides(raw: Mapping[str, Any], overrides: Iterable[tuple[str, Any]]) -> dict[str, Any]:
    """A deep copy of ``raw`` with each (key path, value) set; tables are created as needed.

    >>> apply_overrides({"a": {"b": 1}}, [("a.c", 2), ("d.e", 3)])
    {'a': {'b': 1, 'c': 2}, 'd': {'e': 3}}
    """
    out = copy.deepcopy(dict(raw))
    for path, value in overrides:
        _set_path(out, path, value)
    return out


def _set_path(root: dict[str, Any], path: str, value: Any) -> None:
    parts = _split_path(path)
    node: Any = root
    for i, part in enumerate(parts[:-1]):
        where = _render(parts[: i + 1])
        if isinstance(part, int):
            if not isinstance(node, list) or part >= len(node):
                raise SceneError([Issue(path, value, f"{where} is not an existing array entry")])
            node = node[part]
            continue
        if not isinstance(node, dict):
            raise SceneError([Issue(path, value, f"{_render(parts[:i])} is not a table")])
        nxt = node.setdefault(part, [] if isinstance(parts[i + 1], int) else {})
        node = nxt
    last = parts[-1]
    if isinstance(last, int):
        if not isinstance(node, list) or last >= len(node):
            raise SceneError([Issue(path, value, f"{_render(parts)} is not an existing array entry")])
        node[last] = value
    elif isinstance(node, dict):
        node[last] = value
    else:
        raise SceneError([Issue(path, value, f"{_render(parts[:-1])} is not a table")])


def _render(parts: Sequence[str | int]) -> str:
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else p)
    return out


# ---------------------------------------------------------------------------------------
# Entry points
# ---------------------------------------------------------------------------------------
def _normalise(overrides: Iterable[str | tuple[str, Any]] | Mapping[str, Any]) -> list[tuple[str, Any]]:
    if isinstance(overrides, Mapping):
        return list(overrides.items())
    return [parse_override(o) if isinstance(o, str) else (o[0], o[1]) for o in overrides]


def scene_from_dict(raw: Mapping[str, Any],
                    overrides: Iterable[str | tuple[str, Any]] | Mapping[str, Any] = ()) -> Scene:
    """Validate plain tables (plus overrides) into a :class:`Scene`; raise :class:`SceneError`."""
    merged = apply_overrides(raw, _normalise(overrides))
    issues = _Issues()
    scene = _load_table(Scene, merged, "", issues)
    if issues:
        raise SceneError(issues)
    return scene


def read_toml(path: str | Path) -> dict[str, Any]:
    """The raw tables of a scene file; a missing file or a TOML syntax error is a SceneError."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise SceneError([Issue("<file>", str(p), "scene file not found")]) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SceneError([Issue("<file>", str(p), f"cannot read: {exc}")]) from None
    except tomllib.TOMLDecodeError as exc:
        raise SceneError([Issue("<file>", str(p), f"TOML syntax error: {exc}")]) from None


def load_scene(path: str | Path,
               overrides: Iterable[str | tuple[str, Any]] | Mapping[str, Any] = ()) -> Scene:
    """Read a TOML scene, merge overrides (``"key.path=value"`` strings or pairs), validate.

    The scene's ``name`` defaults to the file stem.
    """
    raw = read_toml(path)
    raw.setdefault("name", Path(path).stem)
    return scene_from_dict(raw, overrides)


def scene_to_dict(scene: Scene) -> dict[str, Any]:
    """The resolved scene as plain data in SI units (``inf`` as the string ``"inf"``).

    ``scene_from_dict(scene_to_dict(s)) == s`` holds for every valid scene.
    """
    return _dump_table(scene)
