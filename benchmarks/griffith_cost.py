"""Critical pressure of the pressurised crack against cost: |p_c − p_LEFM|/p_LEFM against wall time.

Usage::

    python benchmarks/griffith_cost.py [--docs docs]

Quasi-static drained pressurised crack (``topology.griffith``), a = 0.4 m, c = CALIBRATION_C.
Three axes around the reference case (δ = 2.5 cm, h_tip = δ/4, nucleation fraction 1):

(a) tip element size h_tip = δ/2, δ/4, δ/8 at fixed δ = 2.5 cm;
(b) δ/h = 2, 4, 8 by varying δ (1.25, 2.5, 5 cm) at fixed h_tip = 6.25 mm;
(c) topology ``nucleation_fraction`` = 0.25, 0.5, 1 (|ω^β| as a fraction of πδ²/4);
(d) band element size h_band = δ/2 away from the tips (h_tip = δ/4 and δ/8), a cheaper mesh.

(b) moves δ/a with δ/h (a/δ = 32, 16, 8); c was calibrated on the reference case, so its
error is small by construction. Each wall time is the faster of two repeats.

The wall time is that of one p_c run (mesh, assembly, the solves up to the first nucleation),
as in ``benchmarks/griffith_figure.py``. Writes ``<docs>/critical-pressure-vs-cost.csv`` and
``<docs>/critical-pressure-vs-cost.png``; the Pareto front (no other run is both faster and
more accurate) is marked.
"""

from __future__ import annotations

import argparse
import csv
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

A = 0.4
DELTA = 0.025
H_REF = DELTA / 4


def machine() -> str:
    """``lscpu`` model name and the core count."""
    model = "unknown CPU"
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=False).stdout
        for line in out.splitlines():
            if line.startswith("Model name:"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{model}, {os.cpu_count()} cores"


def run_case(delta: float, h_tip: float, fraction: float, h_band: float | None = None, *,
             steps: int = 4, p_max_factor: float = 2.0):
    """p_c of one case; :func:`topology.griffith.critical_pressure` with a nucleation fraction."""
    from topology.griffith import CrackCase, critical_pressure

    case = CrackCase(a=A, delta=delta, h_tip=h_tip, h_band=h_band)
    t0 = time.perf_counter()
    ctl = critical_pressure(case, steps=steps, p_max_factor=p_max_factor, nucleation_fraction=fraction)
    wall = time.perf_counter() - t0
    p_c = ctl.critical_pressure
    return {"delta_m": delta, "h_tip_m": h_tip, "h_band_m": h_band or h_tip, "delta_over_h": delta / h_tip,
            "nucleation_fraction": fraction,
            "cells": ctl.simulation.domain.n_cells, "p_c_Pa": p_c, "p_lefm_Pa": case.lefm,
            "rel_error": abs(p_c - case.lefm) / case.lefm if p_c is not None else float("nan"),
            "wall_s": wall}


def pareto(rows: list[dict]) -> None:
    """Mark rows that no other row beats in both wall time and error."""
    for r in rows:
        r["pareto"] = not any(o is not r and o["wall_s"] <= r["wall_s"] and o["rel_error"] <= r["rel_error"]
                              and (o["wall_s"] < r["wall_s"] or o["rel_error"] < r["rel_error"]) for o in rows)


def main(argv: list[str] | None = None) -> int:
    from topology import CALIBRATION_C

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--docs", default=str(ROOT / "docs"))
    args = ap.parse_args(argv)
    docs = Path(args.docs)
    mach = machine()

    # (axis, δ, h_tip, fraction); the reference case is run once and shared by the three axes
    cases = [("reference", DELTA, H_REF, 1.0),
             ("tip size", DELTA, DELTA / 2, 1.0),
             ("tip size", DELTA, DELTA / 8, 1.0),
             ("delta/h", DELTA / 2, H_REF, 1.0),
             ("delta/h", 2 * DELTA, H_REF, 1.0),
             ("nucleation fraction", DELTA, H_REF, 0.5),
             ("nucleation fraction", DELTA, H_REF, 0.25),
             ("band size", DELTA, H_REF, 1.0, DELTA / 2),
             ("band size", DELTA, DELTA / 8, 1.0, DELTA / 2)]
    run_case(DELTA, DELTA / 2, 1.0)  # warm-up: imports and first-call caches
    rows = []
    for axis, *par in cases:
        r = {"axis": axis, **run_case(*par)}
        r["wall_s"] = min(r["wall_s"], run_case(*par)["wall_s"])
        rows.append(r)
        print({k: (f"{v:.4g}" if isinstance(v, float) else v) for k, v in r.items()}, flush=True)
    pareto(rows)

    docs.mkdir(parents=True, exist_ok=True)
    fields = ["axis", "delta_m", "h_tip_m", "h_band_m", "delta_over_h", "nucleation_fraction", "cells", "p_c_Pa",
              "p_lefm_Pa", "rel_error", "wall_s", "pareto"]
    with open(docs / "critical-pressure-vs-cost.csv", "w", newline="") as f:
        f.write(f"# benchmarks/griffith_cost.py: pressurised crack a = {A} m, quasi-static drained, "
                f"c = {CALIBRATION_C}\n")
        f.write(f"# machine: {mach}\n")
        f.write("# rel_error = |p_c - p_LEFM|/p_LEFM; wall_s = one p_c run (mesh + solves); "
                "pareto = on the error/wall-time Pareto front\n")
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{r[k]:.6g}" if isinstance(r[k], float) else r[k]) for k in fields})

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.2, 4.4))
    style = {"reference": ("k", "*"), "tip size": ("C0", "o"), "delta/h": ("C1", "s"),
             "nucleation fraction": ("C2", "^"), "band size": ("C4", "D")}
    for axis, (col, mk) in style.items():
        sel = [r for r in rows if r["axis"] == axis]
        ax.loglog([r["wall_s"] for r in sel], [r["rel_error"] for r in sel], mk, color=col, ms=8,
                  mfc="none" if axis != "reference" else col, label=axis)
    for r in rows:
        lab = (f"δ/{r['delta_over_h']:.0f}" if r["axis"] == "tip size" else
               f"δ/h={r['delta_over_h']:.0f}" if r["axis"] == "delta/h" else
               f"f={r['nucleation_fraction']:g}" if r["axis"] == "nucleation fraction" else
               f"δ/{r['delta_over_h']:.0f}, band δ/2" if r["axis"] == "band size" else "ref")
        ax.annotate(lab, (r["wall_s"], r["rel_error"]), textcoords="offset points", xytext=(5, 4), fontsize=7)
    front = sorted((r for r in rows if r["pareto"]), key=lambda r: r["wall_s"])
    ax.loglog([r["wall_s"] for r in front], [r["rel_error"] for r in front], "r--", lw=1, label="Pareto front")
    ax.set_xlabel("wall time of one p_c run [s]")
    ax.set_ylabel(r"$|p_c - p_{LEFM}|/p_{LEFM}$")
    ax.set_title(f"Pressurised crack a = {A} m, c = {CALIBRATION_C}\n{mach}", fontsize=9)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.savefig(docs / "critical-pressure-vs-cost.png", dpi=130, bbox_inches="tight")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
