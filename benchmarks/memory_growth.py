"""Resident memory of a topology scene, step by step, and what of it is live at the end.

Usage::

    python benchmarks/memory_growth.py --scene stratified_case1 --steps 64 [--out docs/memory-growth.json]

Runs the runner's loop (``build_simulation``, ``build_controller``, ``sim.step`` /
``controller.after_step``) for ``--steps`` steps and records, after each step, the cells, the
events, the resident size (``VmRSS``) and its peak (``VmHWM``) of this process (Linux
``/proc/self/status``). At the end it collects garbage and calls glibc's ``malloc_trim(0)``,
which returns the heap's free pages to the system: the resident size after it
(``rss_after_trim_mib``) is about the live memory, the rest of ``VmRSS`` freed chunks that glibc
keeps. The entry (``SCENE``) is merged into ``--out`` after every step (``"complete": false``
until the last, so a run killed for memory keeps its rows); the machine is named in it.
"""

from __future__ import annotations

import argparse
import ctypes
import ctypes.util
import functools
import gc
import sys
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from paper_scenes import merge_results  # noqa: E402 - the same locked read-merge-write
from step_breakdown import machine  # noqa: E402 - the machine line of the other benchmarks


def _status_mib(key: str) -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(key + ":"):
                return int(line.split()[1]) / 1024
    raise KeyError(key)  # pragma: no cover - Linux has both keys


def _rss_after_trim() -> float | None:
    """VmRSS after a garbage collection and glibc's ``malloc_trim(0)``; None without glibc."""
    gc.collect()
    try:
        ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):  # pragma: no cover - not glibc
        return None
    return _status_mib("VmRSS")


def _scene(scene_name: str):
    from coupler.scene import load_scene

    return load_scene(ROOT / "scenes" / f"{scene_name}.toml", [])


def run(scene_name: str, steps: int, progress: Callable[[dict], None] | None = None) -> dict:
    """``steps`` steps of the scene; ``progress`` gets the entry so far after each step."""
    import topology
    from coupler.build import build_simulation

    scene = _scene(scene_name)
    entry = {"scene": f"scenes/{scene_name}.toml", "steps": steps, "machine": machine(), "complete": False}
    sim = build_simulation(scene)
    ctl = topology.build_controller(scene, sim)
    sim = ctl.simulation
    rows = []
    c0 = time.process_time()
    for k in range(1, steps + 1):
        report = sim.step(scene.time.dt)
        ctl.after_step(sim, report)
        sim = ctl.simulation
        rows.append({"step": k, "cells": sim.domain.n_cells, "events": len(ctl.events),
                     "rss_mib": _status_mib("VmRSS"), "peak_rss_mib": _status_mib("VmHWM"),
                     "cpu_s": time.process_time() - c0})
        if progress is not None:
            progress({**entry, "rows": list(rows)})
        print(f"  step {k}: cells {rows[-1]['cells']}, RSS {rows[-1]['rss_mib']:.0f} MiB, "
              f"peak {rows[-1]['peak_rss_mib']:.0f} MiB, CPU {rows[-1]['cpu_s']:.0f} s", file=sys.stderr, flush=True)
    return {**entry, "complete": True, "rss_after_trim_mib": _rss_after_trim(), "rows": rows}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", required=True, help="a scene of scenes/ with the topology enabled")
    ap.add_argument("--steps", type=int, required=True)
    ap.add_argument("--out", default=str(ROOT / "docs" / "memory-growth.json"))
    a = ap.parse_args(argv)
    if not (ROOT / "scenes" / f"{a.scene}.toml").is_file():
        ap.error(f"--scene {a.scene!r}: no scenes/{a.scene}.toml")
    planned = _scene(a.scene).time.steps
    if not 1 <= a.steps <= planned:
        ap.error(f"--steps {a.steps}: allowed 1..{planned} (the scene's time.steps)")
    merge = functools.partial(merge_results, Path(a.out), a.scene)
    merge(run(a.scene, a.steps, progress=merge))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
