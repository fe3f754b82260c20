"""What an exported FMU bundles, and the instantiate-time check that it runs the code it was built with.

pythonfmu FMUs loaded into one Python process share one interpreter: a package bundled in
``resources/`` under a name already in ``sys.modules`` (``components``, ``fmu``, or the
facade module of a previously loaded FMU) is silently taken from the first importer. So
every FMU records, in ``resources/tdfrac_data/build_info.json``, the tdfrac version and a
SHA-256 digest of the sources it bundles; at instantiation the facade hashes the sources
that are *actually imported* and refuses to run on a mismatch (:class:`BundleMismatch`).
Set ``TDFRAC_FMU_ALLOW_MISMATCH=1`` to downgrade the error to a logged warning.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import os
import sys
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

__all__ = [
    "BUILD_INFO",
    "DATA_DIR",
    "RUNTIME_FILES",
    "SPEC_FILE",
    "BundleMismatch",
    "check_runtime",
    "describe_variables",
    "load_build_info",
    "package_digest",
    "runtime_digests",
    "tdfrac_version",
]

#: folder inside ``resources/`` with the FMU's data (spec and build info)
DATA_DIR = "tdfrac_data"
SPEC_FILE = "spec.npz"
BUILD_INFO = "build_info.json"
#: the modules of :mod:`fmu` an FMU needs at run time (bundled next to ``components``)
RUNTIME_FILES = ("__init__.py", "naming.py", "spec.py", "bundle.py", "facade.py", "_fmi2.py", "_fmi3.py")
#: environment variable set by the exporter while pythonfmu describes the model
DESCRIBE_ENV = "TDFRAC_FMU_DESCRIBE"
ALLOW_MISMATCH_ENV = "TDFRAC_FMU_ALLOW_MISMATCH"
_FORMAT = "tdfrac-fmu-build/1"


class BundleMismatch(RuntimeError):
    """The code running an FMU is not the code it was exported with."""


def tdfrac_version() -> str:
    """Installed tdfrac distribution version (``0+unknown`` when not installed)."""
    try:
        return importlib.metadata.version("tdfrac")
    except importlib.metadata.PackageNotFoundError:
        return "0+unknown"


def _digest_files(root: Path, names: Iterable[str]) -> str:
    h = hashlib.sha256()
    for name in sorted(names):
        h.update(name.encode() + b"\0")
        h.update((root / name).read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def package_digest(root: str | Path, files: Iterable[str] | None = None) -> str:
    """SHA-256 over the ``.py`` sources of a package folder (or over the listed ``files``)."""
    root = Path(root)
    if files is None:
        files = [p.relative_to(root).as_posix() for p in root.rglob("*.py") if "__pycache__" not in p.parts]
    return _digest_files(root, files)


#: digests of imported code, computed once per process and path: the files of an FMU
#: unzipped earlier may be gone by the time a later FMU reuses its cached modules
_RUNTIME_CACHE: dict[tuple[str, tuple[str, ...] | None], str] = {}


def _cached_digest(root: Path, files: tuple[str, ...] | None = None) -> str:
    key = (str(root), files)
    if key not in _RUNTIME_CACHE:
        _RUNTIME_CACHE[key] = package_digest(root, files)
    return _RUNTIME_CACHE[key]


def runtime_digests(script: str | Path) -> dict[str, str]:
    """Digests of the ``components`` package, the :mod:`fmu` runtime files and the facade *as imported*."""
    import components

    script = Path(script).resolve()
    return {
        "components": _cached_digest(Path(components.__file__).resolve().parent),
        "fmu": _cached_digest(Path(__file__).resolve().parent, RUNTIME_FILES),
        "script": _cached_digest(script.parent, (script.name,)),
    }


def describe_variables() -> bool:
    """True while the exporter lets pythonfmu write the model description.

    At run time the facades skip creating one pythonfmu variable object per scalar (there
    can be 10^5 of them); bulk transfers go through numpy index tables instead.
    """
    return os.environ.get(DESCRIBE_ENV, "") == "1"


def load_build_info(resources: str | Path) -> dict[str, Any]:
    """Read ``resources/tdfrac_data/build_info.json``."""
    path = Path(resources) / DATA_DIR / BUILD_INFO
    try:
        info = json.loads(path.read_text())
    except FileNotFoundError as e:
        raise BundleMismatch(f"{path} missing: this FMU was not exported by tdfrac's fmu.export") from e
    if info.get("format") != _FORMAT:
        raise BundleMismatch(f"{path}: build-info format {info.get('format')!r}, expected {_FORMAT!r}")
    return info


def make_build_info(**fields: Any) -> dict[str, Any]:
    """Build-info record written by the exporter (adds format and version)."""
    return {"format": _FORMAT, "tdfrac_version": tdfrac_version(), **fields}


def check_runtime(info: Mapping[str, Any], script: str | Path, log=None) -> None:
    """Raise :class:`BundleMismatch` unless the running code is the code this FMU bundles.

    Parameters
    ----------
    info
        The FMU's build info.
    script
        File of the facade module actually imported (``resources/<module>.py`` of the
        first FMU in the process that used this module name).
    log
        Optional callable receiving a warning message when mismatches are allowed.
    """
    problems = []
    version = tdfrac_version()
    if info["tdfrac_version"] != version and version != "0+unknown":
        problems.append(f"tdfrac {version} is installed, the FMU was exported with {info['tdfrac_version']}")
    running = runtime_digests(script)
    for key, built in info["digests"].items():
        if running.get(key) != built:
            problems.append(f"{key} sources differ from the exported ones (sha256 {running.get(key, '?')[:12]} "
                            f"vs {built[:12]})")
    if not problems:
        return
    where = {k: str(Path(sys.modules[k].__file__).parent) for k in ("components", "fmu") if k in sys.modules}
    msg = (f"FMU '{info['module']}' ({info['component']}, exported {info['created']}): "
           + "; ".join(problems)
           + f". Running code comes from {where} and {script}. Re-export the FMU with this tdfrac, "
           "or load FMUs exported from one tdfrac checkout only (FMUs in one process share modules).")
    if os.environ.get(ALLOW_MISMATCH_ENV, "") == "1":
        if log is not None:
            log(msg)
        return
    raise BundleMismatch(msg)
