"""``tdfrac``: run, validate and show scenes (a thin layer over :mod:`coupler.run`).

Exit codes: 0 success, 2 bad input (invalid scene, bad ``--set``/``--probe``, bad
arguments), 1 failed run (for example a coupling that did not converge; the message says
why). Errors are one readable message on standard error, never a traceback.

>>> main(["validate", str(Path(__file__).parents[1] / "scenes" / "terzaghi.toml"), "--set", "time.steps=0"])
2
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from .scene import Issue, Scene, SceneError, load_scene

__all__ = ["main", "parse_probe"]

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2
_PROBE = re.compile(r"([A-Za-z_][A-Za-z0-9_\-]*)=([A-Za-z_]+)@([^,@]+),([^,@]+)")


def parse_probe(text: str) -> tuple[str, dict[str, Any]]:
    """``NAME=FIELD@X,Y`` → an override of ``output.probes.NAME`` (coordinates in metres).

    >>> parse_probe("pm=pressure@0.5,2")
    ('output.probes.pm', {'field': 'pressure', 'at': [0.5, 2.0]})
    """
    m = _PROBE.fullmatch(text.strip())
    if m is None:
        raise SceneError([Issue("--probe", text, "expected NAME=FIELD@X,Y, e.g. p1=pressure@0.5,2.0")])
    name, fld, x, y = m.groups()
    try:
        at = [float(x), float(y)]
    except ValueError:
        raise SceneError([Issue("--probe", text, "X and Y must be numbers (metres)")]) from None
    return f"output.probes.{name}", {"field": fld, "at": at}


def _overrides(args: argparse.Namespace) -> list[Any]:
    return [*(args.set or []), *(parse_probe(p) for p in (getattr(args, "probe", None) or []))]


def _scene(args: argparse.Namespace) -> Scene:
    return load_scene(args.scene, _overrides(args))


# ---------------------------------------------------------------------------------------
# Commands
# ---------------------------------------------------------------------------------------
def _cmd_validate(args: argparse.Namespace) -> int:
    from .run import validate

    scene = _scene(args)
    c = validate(scene)
    print(f"{args.scene}: valid scene {scene.name!r} ({c.domain.n_cells} cells, {c.domain.n_nodes} nodes, "
          f"{scene.time.steps} steps to t = {scene.time.end:g} s)")
    return EXIT_OK


def _cmd_show(args: argparse.Namespace) -> int:
    from .run import show

    path = show(_scene(args), args.out)
    print(f"wrote {path}")
    return EXIT_OK


def _run_target(args: argparse.Namespace) -> tuple[Scene, Path, bool]:
    """Scene, output directory and resume flag from ``run``'s arguments."""
    from .run import resume_scene

    resume_dir = args.resume if isinstance(args.resume, str) else None
    if resume_dir and args.out and Path(args.out) != Path(resume_dir):
        raise SceneError([Issue("--out", args.out, f"differs from --resume {resume_dir}")])
    if args.scene is None:
        out = resume_dir or args.out
        if not (args.resume and out):
            raise SceneError([Issue("SCENE", None, "give a scene file, or --resume DIR")])
        if _overrides(args):
            raise SceneError([Issue("--set", args.set or args.probe, "overrides need the SCENE file")])
        return resume_scene(out), Path(out), True
    scene = _scene(args)
    out = Path(resume_dir or args.out or Path("out") / (scene.name or "scene"))
    return scene, out, bool(args.resume)


def _progress_bar() -> tuple[Callable[..., None] | None, Callable[[], None]]:
    """A tqdm bar on standard error when it is a terminal (else no progress)."""
    if not sys.stderr.isatty() or os.environ.get("TDFRAC_NO_PROGRESS"):
        return None, lambda: None
    from tqdm import tqdm

    bar: dict[str, Any] = {}

    def update(p: Any) -> None:
        if "bar" not in bar:
            bar["bar"] = tqdm(total=p.steps, initial=p.step - 1, unit="step", file=sys.stderr, dynamic_ncols=True)
        bar["bar"].update(1)
        dt = "" if p.steps is not None or p.dt is None else f", adaptive dt = {p.dt:.3g} s"
        bar["bar"].set_postfix_str(f"t = {p.time:.4g}/{p.end:.4g} s{dt}, coupling iterations {p.iterations}")

    return update, lambda: bar["bar"].close() if "bar" in bar else None


def _cmd_run(args: argparse.Namespace) -> int:
    from .run import run

    scene, out, resume = _run_target(args)
    progress, close = _progress_bar()
    try:
        res = run(scene, out, resume=resume, progress=progress, fmu_dir=args.fmu)
    finally:
        close()
    s = res.summary
    since = "" if res.resumed_from_step is None else f" (resumed from step {res.resumed_from_step})"
    done = "completed" if s["status"] == "completed" else f"stopped ({s['stop_reason']}) after"
    print(f"{done} {s['steps']} steps to t = {s['time_s']:g} s in {s['wall_time_s']:.1f} s{since}; "
          f"outputs in {out}")
    capped = (s.get("topology") or {}).get("capped_steps", 0)
    if capped:
        print(f"note: {capped} step(s) stopped at topology.max_inner_iterations nucleations with the "
              f"growth not settled (first at t = {s['topology']['capped_times_s'][0]:g} s; "
              "summary.json: topology.capped_times_s)")
    return EXIT_OK


def _cmd_export_fmu(args: argparse.Namespace) -> int:
    from fmu.export import export_scene

    paths = export_scene(_scene(args), args.out, None if args.all else args.component, args.fmi, source=args.scene)
    print("wrote " + ", ".join(str(p) for p in paths))
    return EXIT_OK


# ---------------------------------------------------------------------------------------
# Parser
# ---------------------------------------------------------------------------------------
def _add_overrides(p: argparse.ArgumentParser, probes: bool = True) -> None:
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a scene value; VALUE is TOML (e.g. material.biot_modulus=inf, "
                        "material.E='10 GPa', time.steps=20); repeatable")
    if probes:
        p.add_argument("--probe", action="append", metavar="NAME=FIELD@X,Y",
                       help="add a point probe; FIELD is pressure, displacement_x, displacement_y, "
                            "mean_total_stress or damage; X, Y in metres; repeatable")


def build_parser() -> argparse.ArgumentParser:
    """The ``tdfrac`` argument parser."""
    parser = argparse.ArgumentParser(
        prog="tdfrac", description="Coupled poroelastic runs from TOML scenes (topological-derivative fracturing).",
        epilog="Exit codes: 0 success, 2 bad input, 1 failed run.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    r = sub.add_parser("run", help="run a scene and write its outputs",
                       description="Run a scene; write summary.json, probes.csv, a VTU series (fields.pvd), "
                                   "figures and checkpoints to the output directory.")
    r.add_argument("scene", nargs="?", metavar="SCENE", help="scene TOML file (optional with --resume DIR)")
    _add_overrides(r)
    r.add_argument("--out", metavar="DIR", help="output directory (default: out/<scene name>)")
    r.add_argument("--resume", nargs="?", const=True, default=False, metavar="DIR",
                   help="continue a killed run from its last checkpoint (in --out, or in DIR)")
    r.add_argument("--fmu", metavar="DIR", help="run through the FMUs of 'tdfrac export-fmu SCENE --all --out DIR'")
    r.set_defaults(func=_cmd_run)

    e = sub.add_parser("export-fmu", help="export the scene's components as FMUs (FMI 2 or 3)",
                       description="Build one FMU per component for the scene's mesh; --all also writes "
                                   "SystemStructure.ssd and system.ssp describing their connections.")
    e.add_argument("scene", metavar="SCENE", help="scene TOML file")
    which = e.add_mutually_exclusive_group(required=True)
    which.add_argument("--component", choices=("mechanics", "flow"), help="the component to export")
    which.add_argument("--all", action="store_true", help="both FMUs plus the SSP system description")
    e.add_argument("--fmi", type=int, choices=(2, 3), default=2, help="FMI version (default 2)")
    _add_overrides(e, probes=False)
    e.add_argument("--out", metavar="DIR", required=True, help="output directory")
    e.set_defaults(func=_cmd_export_fmu)

    v = sub.add_parser("validate", help="check a scene without running it",
                       description="Check a scene (schema, units, ranges, mesh); exit 2 on any error.")
    v.add_argument("scene", metavar="SCENE", help="scene TOML file")
    _add_overrides(v)
    v.set_defaults(func=_cmd_validate)

    s = sub.add_parser("show", help="draw mesh, materials, fault, well and boundaries",
                       description="Write a figure of the mesh, named boundaries, fault, well, probes and materials.")
    s.add_argument("scene", metavar="SCENE", help="scene TOML file")
    _add_overrides(s)
    s.add_argument("--out", metavar="FILE.png", required=True, help="figure file to write")
    s.set_defaults(func=_cmd_show)
    return parser


def _fail(kind: str, exc: BaseException) -> None:
    print(f"tdfrac: {kind}: {exc}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``tdfrac``; returns the exit code."""
    from .output import OutputError
    from .settings import CouplingDidNotConverge

    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except SceneError as exc:
        _fail("invalid input", exc)
        return EXIT_BAD_INPUT
    except (CouplingDidNotConverge, FloatingPointError, OutputError, RuntimeError) as exc:
        _fail("run failed", exc)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print("tdfrac: interrupted; continue with 'tdfrac run --resume DIR'", file=sys.stderr)
        return EXIT_FAILED
    except Exception as exc:
        _fail("internal error", f"{type(exc).__name__}: {exc}")
        if os.environ.get("TDFRAC_DEBUG"):
            traceback.print_exc()
        return EXIT_FAILED
