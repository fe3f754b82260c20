"""Export components as FMUs (FMI 2 via pythonfmu, FMI 3 via pythonfmu3) and the pair as an SSP system.

:func:`export_fmu` stages a ``resources`` folder — the facade script under its unique
module stem, copies of the ``components`` package and of the :mod:`fmu` run-time modules,
and ``tdfrac_data/`` with the component spec and the build info (version and source
digests checked at instantiation) — and lets pythonfmu build from it. Both builders
instantiate the facade once to write the model description; the exporter then

* FMI 2: adds the ``InitialUnknowns`` pythonfmu 0.7 omits (NTNU-IHB/PythonFMU#193) and the
  units of every Real, so ``fmpy.validation.validate_fmu`` is clean;
* both: switches ``canGetAndSetFMUstate``/``canSerializeFMUstate`` on (the facades route
  state through the component's deep-copied ``get_state``).

:func:`export_all` writes ``mechanics.fmu``, ``flow.fmu`` and ``SystemStructure.ssd`` (SSP
1.0) describing their connections, plus ``system.ssp`` (the same files zipped) for tools
that load SSP archives. SSP has no notion of iteration, so the fixed-stress loop is
recorded as an annotation; tdfrac's own coupler drives it (``tdfrac run SCENE --fmu DIR``).

Examples
--------
>>> from fmu.export import facade_script
>>> facade_script("flow", 2).name, facade_script("mechanics", 3).name
('flow_fmu.py', 'mechanics_fmu3.py')
"""

from __future__ import annotations

import contextlib
import datetime
import json
import os
import shutil
import sys
import tempfile
import zipfile
from collections.abc import Iterator, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

import numpy as np

import components
from components.interface import mean_stress_names

from .bundle import (
    BUILD_INFO,
    DATA_DIR,
    DESCRIBE_ENV,
    RUNTIME_FILES,
    SPEC_FILE,
    make_build_info,
    package_digest,
)
from .naming import UNIT_EXPONENTS, FmiField, fmi_fields, variable_to_dict
from .spec import COMPONENTS, ComponentSpec

__all__ = ["FMI_VERSIONS", "SystemExport", "export_all", "export_fmu", "export_scene", "facade_script",
           "stage_resources", "write_ssd"]

FMI_VERSIONS = (2, 3)
_HERE = Path(__file__).resolve().parent
_STEMS = {("mechanics", 2): "mechanics_fmu", ("flow", 2): "flow_fmu",
          ("mechanics", 3): "mechanics_fmu3", ("flow", 3): "flow_fmu3"}
#: host packages the FMU needs at run time (written to resources/requirements.txt)
_REQUIREMENTS = ("numpy>=1.26", "scipy>=1.11", "scikit-fem>=10")


class ExportError(RuntimeError):
    """The FMU could not be built or post-processed."""


def facade_script(component: str, fmi_version: int) -> Path:
    """The facade module of a component for an FMI version."""
    _check(component, fmi_version)
    return _HERE / f"{_STEMS[(component, fmi_version)]}.py"


def _check(component: str, fmi_version: int) -> None:
    if component not in COMPONENTS:
        raise ValueError(f"component {component!r}: allowed {', '.join(COMPONENTS)}")
    if fmi_version not in FMI_VERSIONS:
        raise ValueError(f"fmi_version {fmi_version!r}: allowed 2 or 3")


# -- staging -------------------------------------------------------------------------------
def stage_resources(spec: ComponentSpec, component: str, dest: str | Path, fmi_version: int = 2) -> Path:
    """Write the content of an FMU's ``resources/`` folder to ``dest`` and return the script path.

    The folder can also be handed directly to a facade class as ``resources=`` (in-process
    facade tests, no FMU built).
    """
    _check(component, fmi_version)
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    script = facade_script(component, fmi_version)
    shutil.copy2(script, dest / script.name)
    shutil.copytree(Path(components.__file__).resolve().parent, dest / "components", dirs_exist_ok=True,
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    (dest / "fmu").mkdir(exist_ok=True)
    for name in RUNTIME_FILES:
        shutil.copy2(_HERE / name, dest / "fmu" / name)
    data = dest / DATA_DIR
    spec.save(data / SPEC_FILE)
    solver = spec.build(component)
    info = make_build_info(
        component=component, fmi_version=fmi_version, module=script.stem,
        created=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        n_nodes=spec.n_nodes, n_cells=spec.n_cells, mesh_sha256=spec.mesh_sha256, spec_sha256=spec.sha256(),
        metadata=dict(spec.metadata),
        variables=[variable_to_dict(v) for v in solver.variables.values()],
        digests={"components": package_digest(dest / "components"),
                 "fmu": package_digest(dest / "fmu", RUNTIME_FILES),
                 "script": package_digest(dest, [script.name])},
    )
    (data / BUILD_INFO).write_text(json.dumps(info, indent=1))
    (dest / "requirements.txt").write_text("\n".join(_REQUIREMENTS) + "\n")
    return dest / script.name


@contextlib.contextmanager
def _isolated_build(stem: str) -> Iterator[None]:
    """Let pythonfmu import the staged facade, then undo its sys.path/sys.modules changes."""
    saved_path = list(sys.path)
    saved_module = sys.modules.get(stem)
    old_env = os.environ.get(DESCRIBE_ENV)
    os.environ[DESCRIBE_ENV] = "1"
    try:
        yield
    finally:
        sys.path[:] = saved_path
        if saved_module is None:
            sys.modules.pop(stem, None)
        else:
            sys.modules[stem] = saved_module
        if old_env is None:
            os.environ.pop(DESCRIBE_ENV, None)
        else:
            os.environ[DESCRIBE_ENV] = old_env


def export_fmu(spec: ComponentSpec, component: str, out_dir: str | Path, fmi_version: int = 2, *,
               filename: str | None = None) -> Path:
    """Build the FMU of one component for the spec's mesh.

    Parameters
    ----------
    spec
        Mesh, material and parameters (see :class:`fmu.spec.ComponentSpec`).
    component
        ``"mechanics"`` or ``"flow"``.
    out_dir
        Destination folder (created).
    fmi_version
        2 (pythonfmu, indexed scalars) or 3 (pythonfmu3, arrays).
    filename
        FMU file name; default ``<component>.fmu``.

    Returns
    -------
    Path
        The written ``.fmu``.
    """
    _check(component, fmi_version)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / (filename or f"{component}.fmu")
    with tempfile.TemporaryDirectory(prefix="tdfrac_fmu_") as tmp:
        stage = Path(tmp) / "stage"
        script = stage_resources(spec, component, stage, fmi_version)
        project = [p for p in stage.iterdir() if p != script]
        build_dir = Path(tmp) / "build"
        with _isolated_build(script.stem):
            if fmi_version == 2:
                from pythonfmu.builder import FmuBuilder as Builder2

                built = Builder2.build_FMU(script, dest=build_dir, project_files=project,
                                           canGetAndSetFMUstate="true", canSerializeFMUstate="true")
            else:
                from pythonfmu3.builder import FmuBuilder as Builder3

                built = Builder3.build_FMU(script, dest=build_dir, project_files=project,
                                           canGetAndSetFMUState="true", canSerializeFMUState="true")
        solver = spec.build(component)
        fields = fmi_fields(solver.variables.values(), spec.n_nodes, spec.n_cells)
        starts = {f.name: np.asarray(solver.get(f.variable), dtype=float).reshape(-1)[f.component::f.ncomp]
                  for f in fields if f.causality != "output"}
        _rewrite_model_description(Path(built), target, fields, fmi_version, starts)
    return target


# -- model description post-processing ---------------------------------------------------------
def _rewrite_model_description(src: Path, dest: Path, fields: list[FmiField], fmi_version: int,
                               starts: Mapping[str, np.ndarray]) -> None:
    with zipfile.ZipFile(src) as zin:
        root = ET.fromstring(zin.read("modelDescription.xml"))
        if fmi_version == 2:
            _patch_fmi2(root, fields, starts)
        else:
            _patch_fmi3(root)
        xml = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
        tmp = dest.with_suffix(".fmu.part")
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
            zout.writestr("modelDescription.xml", xml)
            for item in zin.infolist():
                if item.filename != "modelDescription.xml":
                    zout.writestr(item, zin.read(item.filename))
    tmp.replace(dest)


def _unit_definitions(units: set[str], tag_unit: str = "Unit") -> ET.Element:
    defs = ET.Element("UnitDefinitions")
    for u in sorted(units):
        el = ET.SubElement(defs, tag_unit, name=u)
        ET.SubElement(el, "BaseUnit", {k: str(v) for k, v in UNIT_EXPONENTS.get(u, {}).items()})
    return defs


def _patch_fmi2(root: ET.Element, fields: list[FmiField], starts: Mapping[str, np.ndarray]) -> None:
    """Add UnitDefinitions, Real units and the ModelStructure/InitialUnknowns pythonfmu omits.

    Start values are rewritten with ``repr`` (pythonfmu writes ``.16g``, which does not
    round-trip every double).
    """
    unit_of = {f.name: f.unit for f in fields}
    variables = root.find("ModelVariables")
    if variables is None:
        raise ExportError("modelDescription.xml has no ModelVariables")
    used: set[str] = set()
    outputs = []
    for index, sv in enumerate(variables.findall("ScalarVariable"), start=1):
        name = sv.get("name", "")
        base = name.split("[", 1)[0]
        real = sv.find("Real")
        if real is not None and base in unit_of:
            real.set("unit", unit_of[base])
            used.add(unit_of[base])
            if base in starts and real.get("start") is not None:
                entry = int(name[len(base) + 1:-1]) - 1 if name != base else 0
                real.set("start", repr(float(starts[base][entry])))
        if sv.get("causality") == "output" and sv.get("initial") in (None, "approx", "calculated"):
            outputs.append(index)
    if used:
        pos = list(root).index(root.find("CoSimulation")) + 1
        root.insert(pos, _unit_definitions(used))
    structure = root.find("ModelStructure")
    if structure is None:
        structure = ET.SubElement(root, "ModelStructure")
    for old in structure.findall("InitialUnknowns"):
        structure.remove(old)
    if outputs:
        init = ET.Element("InitialUnknowns")
        for index in outputs:
            ET.SubElement(init, "Unknown", index=str(index))
        # order in FMI 2: Outputs, Derivatives, InitialUnknowns
        structure.append(init)


def _patch_fmi3(root: ET.Element) -> None:
    """pythonfmu3 copies a stale option value into canHandleVariableCommunicationStepSize; fix it."""
    cs = root.find("CoSimulation")
    if cs is not None:
        cs.set("canHandleVariableCommunicationStepSize", "true")


# -- SSP ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SystemExport:
    """Files written by :func:`export_all`."""

    mechanics: Path
    flow: Path
    ssd: Path
    ssp: Path


#: the data exchanged by the fixed-stress split: (from, to, variable)
CONNECTIONS = (("flow", "mechanics", "pressure"), ("mechanics", "flow", "mean_total_stress"))
_SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
_SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
_TDF = "urn:tdfrac:coupling:1"


def export_all(spec: ComponentSpec, out_dir: str | Path, fmi_version: int = 2, *,
               coupling: Mapping[str, Any] | Any | None = None) -> SystemExport:
    """Export both FMUs and an SSP system description into ``out_dir``.

    ``coupling`` (a :class:`coupler.settings.CouplingSettings` or a mapping) is recorded in
    the SSD annotation for readers; the FMUs do not depend on it.
    """
    out_dir = Path(out_dir)
    mech = export_fmu(spec, "mechanics", out_dir, fmi_version)
    flow = export_fmu(spec, "flow", out_dir, fmi_version)
    ssd = write_ssd(spec, out_dir / "SystemStructure.ssd", fmi_version,
                    sources={"mechanics": mech.name, "flow": flow.name}, coupling=coupling)
    ssp = out_dir / "system.ssp"
    with zipfile.ZipFile(ssp, "w", zipfile.ZIP_STORED) as z:
        z.write(ssd, arcname="SystemStructure.ssd")
        z.write(mech, arcname=mech.name)
        z.write(flow, arcname=flow.name)
    return SystemExport(mechanics=mech, flow=flow, ssd=ssd, ssp=ssp)


def _connections(flow: Any) -> tuple[tuple[str, str, str], ...]:
    """:data:`CONNECTIONS` with σ̄ in the form ``flow`` takes (cell means, or vertex values for P2)."""
    sigma = mean_stress_names(flow)[0]
    return tuple((a, b, sigma if v == "mean_total_stress" else v) for a, b, v in CONNECTIONS)


def _connector_names(field: FmiField, fmi_version: int) -> list[str]:
    return field.scalar_names() if fmi_version == 2 else [field.name]


def write_ssd(spec: ComponentSpec, path: str | Path, fmi_version: int = 2, *,
              sources: Mapping[str, str] | None = None, coupling: Mapping[str, Any] | Any | None = None) -> Path:
    """Write ``SystemStructure.ssd`` (SSP 1.0) for the mechanics/flow pair of ``spec``.

    Connectors are the exchanged fields (flow ``pressure`` → mechanics ``pressure``,
    mechanics ``mean_total_stress`` → flow ``mean_total_stress``), the system input
    ``well_pressure`` and the identity parameters; FMI 2 lists one connector per scalar,
    FMI 3 one per array.
    """
    _check("flow", fmi_version)
    sources = dict(sources or {"mechanics": "mechanics.fmu", "flow": "flow.fmu"})
    ET.register_namespace("ssc", _SSC)
    ET.register_namespace("ssd", _SSD)
    ET.register_namespace("tdfrac", _TDF)
    q = lambda ns, tag: f"{{{ns}}}{tag}"  # noqa: E731
    root = ET.Element(q(_SSD, "SystemStructureDescription"), {
        "version": "1.0", "name": spec.metadata.get("scene", "tdfrac"),
        "generationTool": "tdfrac fmu.export",
        "generationDateAndTime": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")})
    system = ET.SubElement(root, q(_SSD, "System"), name="poroelastic_split")
    sys_conn = ET.SubElement(system, q(_SSD, "Connectors"))
    wp = ET.SubElement(sys_conn, q(_SSD, "Connector"), name="well_pressure", kind="input",
                       description="prescribed well pressure")
    ET.SubElement(wp, q(_SSC, "Real"), unit="Pa")
    elements = ET.SubElement(system, q(_SSD, "Elements"))
    built = {kind: spec.build(kind) for kind in COMPONENTS}
    fields = {kind: {f.name: f for f in fmi_fields(built[kind].variables.values(), spec.n_nodes,
                                                   spec.n_cells)} for kind in COMPONENTS}
    exchanged = _connections(built["flow"])
    units = {"Pa"}
    for kind in COMPONENTS:
        comp = ET.SubElement(elements, q(_SSD, "Component"), name=kind, source=sources[kind],
                             type="application/x-fmu-sharedlibrary")
        conns = ET.SubElement(comp, q(_SSD, "Connectors"))
        for name, typ in (("n_nodes", "Integer"), ("n_cells", "Integer"), ("mesh_sha256", "String")):
            ET.SubElement(ET.SubElement(conns, q(_SSD, "Connector"), name=name, kind="parameter"), q(_SSC, typ))
        wanted = [v for a, b, v in exchanged if kind in (a, b)] + (["well_pressure"] if kind == "flow" else [])
        for f in (f for var in wanted for f in fields[kind].values() if f.variable == var):
            units.add(f.unit)
            for cname in _connector_names(f, fmi_version):
                c = ET.SubElement(conns, q(_SSD, "Connector"), name=cname, kind=f.causality)
                ET.SubElement(c, q(_SSC, "Real"), unit=f.unit)
    connections = ET.SubElement(system, q(_SSD, "Connections"))
    ET.SubElement(connections, q(_SSD, "Connection"), startConnector="well_pressure", endElement="flow",
                  endConnector="well_pressure")
    for a, b, var in exchanged:
        for cname in (c for f in fields[a].values() if f.variable == var for c in _connector_names(f, fmi_version)):
            ET.SubElement(connections, q(_SSD, "Connection"), startElement=a, startConnector=cname,
                          endElement=b, endConnector=cname)
    unit_root = ET.SubElement(root, q(_SSD, "Units"))
    for u in sorted(units):
        el = ET.SubElement(unit_root, q(_SSC, "Unit"), name=u)
        ET.SubElement(el, q(_SSC, "BaseUnit"), {k: str(v) for k, v in UNIT_EXPONENTS.get(u, {}).items()})
    ET.SubElement(root, q(_SSD, "DefaultExperiment"), startTime="0")
    ann = ET.SubElement(ET.SubElement(root, q(_SSD, "Annotations")), q(_SSC, "Annotation"), type="org.tdfrac.coupling")
    info = ET.SubElement(ann, q(_TDF, "Coupling"), scheme=_coupling_dict(coupling).get("scheme", "fixed_stress"),
                         fmiVersion=str(fmi_version), meshSha256=spec.mesh_sha256,
                         nNodes=str(spec.n_nodes), nCells=str(spec.n_cells))
    ET.SubElement(info, q(_TDF, "Note"), text=(
        "Iterative fixed-stress split with rollback: per time step get both FMU states, then repeat "
        "{set state; flow(mean_total_stress, pressure_iterate = previous pressure); mechanics(pressure)} "
        "until pressure and mean_total_stress stop changing; after convergence set flow "
        "reference_mean_total_stress = mechanics mean_total_stress. SSP cannot express this loop: "
        "run it with `tdfrac run SCENE --fmu DIR`. The connections above are the data flow of one pass."))
    for k, v in sorted(_coupling_dict(coupling).items()):
        ET.SubElement(info, q(_TDF, "Setting"), name=k, value=str(v))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ET.ElementTree(root).write(path, encoding="UTF-8", xml_declaration=True)
    return path


def _coupling_dict(coupling: Mapping[str, Any] | Any | None) -> dict[str, Any]:
    if coupling is None:
        return {}
    if isinstance(coupling, Mapping):
        return dict(coupling)
    return asdict(coupling)


def export_scene(scene: Any, out_dir: str | Path, component: str | None = None, fmi_version: int = 2,
                 *, source: str | None = None) -> list[Path]:
    """``tdfrac export-fmu``: FMUs for a scene (one component, or both plus the SSP when ``component`` is None).

    ``scene`` is a :class:`coupler.scene.Scene`; its mesh, material and parameters become the
    FMUs' bundled spec (the scene's name and ``source`` are recorded as metadata).
    """
    from coupler.build import build_components

    c = build_components(scene)
    meta = {"scene": str(getattr(scene, "name", "") or "scene")}
    if source:
        meta["source"] = str(source)
    spec = ComponentSpec(domain=c.domain, material=c.material, mechanics=c.mechanics, flow=c.flow, metadata=meta)
    if component is None:
        res = export_all(spec, out_dir, fmi_version, coupling=scene.coupling.settings())
        return [res.mechanics, res.flow, res.ssd, res.ssp]
    return [export_fmu(spec, component, out_dir, fmi_version)]
