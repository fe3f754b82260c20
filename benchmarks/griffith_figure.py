"""Griffith check of the topology controller: p_c(a) against √(E′G_c/(πa)), and tip-size halving.

Usage::

    python benchmarks/griffith_figure.py [--docs docs]

Quasi-static drained pressurised crack (``topology.griffith``), δ = 2.5 cm, c = CALIBRATION_C.
Writes ``<docs>/figures/griffith.png`` and ``<docs>/griffith-results.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv: list[str] | None = None) -> int:
    from topology import CALIBRATION_C
    from topology.griffith import CrackCase, critical_pressure

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--docs", default=str(ROOT / "docs"))
    a = ap.parse_args(argv)
    docs = Path(a.docs)
    delta = 0.025
    lengths = [0.1, 0.2, 0.4, 0.8, 1.6]
    rows = []
    for half in lengths:
        for n in (4, 8):
            if n == 8 and half > 0.4:
                continue
            t0 = time.perf_counter()
            case = CrackCase(a=half, delta=delta, h_tip=delta / n)
            ctl = critical_pressure(case)
            rows.append({"a_m": half, "h_tip_m": delta / n, "cells": ctl.simulation.domain.n_cells,
                         "p_c_Pa": ctl.critical_pressure, "p_lefm_Pa": case.lefm,
                         "ratio": ctl.critical_pressure / case.lefm, "wall_s": time.perf_counter() - t0})
            print(rows[-1], flush=True)
    coarse = [r for r in rows if r["h_tip_m"] == delta / 4]
    rate = float(np.polyfit(np.log([r["a_m"] for r in coarse]), np.log([r["p_c_Pa"] for r in coarse]), 1)[0])
    out = {"calibration_c": CALIBRATION_C, "delta_m": delta, "fitted_exponent": rate, "runs": rows}
    docs.mkdir(parents=True, exist_ok=True)
    (docs / "griffith-results.json").write_text(json.dumps(out, indent=1) + "\n")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 4))
    aa = np.geomspace(0.08, 2.0, 50)
    ax.loglog(aa, [CrackCase(a=x, delta=delta).lefm / 1e6 for x in aa], "k-", label=r"$\sqrt{E'G_c/(\pi a)}$")
    for n, mk in ((4, "o"), (8, "s")):
        sel = [r for r in rows if r["h_tip_m"] == delta / n]
        ax.loglog([r["a_m"] for r in sel], [r["p_c_Pa"] / 1e6 for r in sel], mk, mfc="none",
                  label=f"topology controller, tip size δ/{n}")
    ax.set_xlabel("crack half-length a [m]")
    ax.set_ylabel("critical pressure [MPa]")
    ax.set_title(f"Griffith check: c = {CALIBRATION_C}, δ = {delta} m, fitted exponent {rate:.3f}", fontsize=9)
    ax.legend(fontsize=8)
    (docs / "figures").mkdir(parents=True, exist_ok=True)
    fig.savefig(docs / "figures" / "griffith.png", dpi=130, bbox_inches="tight")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
