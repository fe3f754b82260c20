"""Charts of where the coupling and the P1-P1 discretisation fail, with their CSVs.

The set-ups are those the stability tests assert on: this script loads
``tests/stability/conftest.py`` by path, so chart and test cannot drift apart.

* ``docs/split-contraction-vs-tau.{png,csv}``: asymptotic contraction factor of the plain
  drained, fixed-strain, undrained and fixed-stress splits on the uniaxial Terzaghi column
  against τ = α²M/K_dr with K_dr = λ+2μ, for P1-P1 and P2-P1, with the von Neumann curves;
  fixed-stress with three K_dr for L (3D, 2D, oedometric).
* ``docs/stabilisation-L.{png,csv}``: contraction against the L scale s on the intact footing
  (L = s·α²/K_2D; three storage / κΔt groups, P1-P1 and P2-P1, plain and AA(5)), and
  iterations on the damaged band against ρ0 (global/cell-wise L, plain/AA(5), k_f/k_r).
* ``docs/p1p1-overshoot.{png,csv}`` and ``docs/p1p1-thresholds.csv``: overshoot of Terzaghi's
  first step from rest against r = c_vΔt/h², and the monotonicity thresholds at three
  tolerances.

    python benchmarks/stability_charts.py
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def _load(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod  # dataclasses resolve annotations through sys.modules
    spec.loader.exec_module(mod)
    return mod


cases = _load("tdfrac_stability_cases", ROOT / "tests" / "stability" / "conftest.py")
p1p1 = _load("tdfrac_stability_p1p1", ROOT / "tests" / "stability" / "test_p1p1_small_dt.py")


def _write_csv(path: Path, rows: list[dict], header: str) -> None:
    with open(path, "w", newline="") as fh:
        fh.write(f"# {header}\n")
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# -- 1. splits against τ ---------------------------------------------------------------
SPLIT_DT = 1e-3  # κMΔt/H², as in tests/stability/test_split_tau.py


def split_rows(taus) -> list[dict]:
    from components.flow import FlowParams

    variants = [("drained", "3d"), ("fixed_strain", "3d"), ("undrained", "3d"),
                ("fixed_stress", "3d"), ("fixed_stress", "2d"), ("fixed_stress", "oedometric")]
    rows = []
    for element in ("P1", "P2"):
        for scheme, bulk in variants:
            for tau in taus:
                m = tau * cases.K_V
                sim = cases.column(biot_modulus=m, element=element,
                                   coupling=cases.plain(scheme, rel_tol=1e-8, max_iterations=2000),
                                   flow=FlowParams(drained=("top",), bulk_modulus=bulk))
                o = cases.run_one_step(sim, SPLIT_DT / (cases.KAPPA * m))
                label = scheme if scheme != "fixed_stress" else f"fixed_stress L=α²/K_{bulk}"
                rows.append(dict(element=f"{element}-P1", scheme=label, tau=float(tau), converged=o.converged,
                                 diverged=o.diverged, iterations=o.iterations, contraction=o.contraction))
    return rows


def split_chart(rows: list[dict], path: Path) -> None:
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.6), sharey=True)
    t = np.logspace(-1, 2, 200)
    kr = cases.K_V / cases.K_3D
    theory = {"drained / fixed-strain: τ": t, "undrained bound τ/(1+τ)": t / (1 + t),
              "fixed-stress (K_3D), smooth mode": t * (kr - 1) / (1 + t * kr)}
    styles = {"drained": ("tab:red", "o"), "fixed_strain": ("tab:orange", "x"), "undrained": ("tab:purple", "s"),
              "fixed_stress L=α²/K_3d": ("tab:blue", "D"), "fixed_stress L=α²/K_2d": ("tab:cyan", "v"),
              "fixed_stress L=α²/K_oedometric": ("tab:green", "^")}
    for ax, element in zip(axes, ("P1-P1", "P2-P1"), strict=True):
        for (lab, y), ls in zip(theory.items(), ("-", "--", ":"), strict=True):
            ax.loglog(t, y, "k", ls=ls, lw=0.8, label=lab)
        for scheme, (c, mk) in styles.items():
            rs = [r for r in rows if r["element"] == element and r["scheme"] == scheme]
            y = np.maximum([r["contraction"] for r in rs], 1e-4)
            ax.loglog([r["tau"] for r in rs], y, mk, color=c, ms=5, mfc="none", label=scheme)
        ax.axhline(1.0, color="grey", lw=0.8)
        ax.axvline(1.0, color="grey", lw=0.5, ls=":")
        ax.set_title(f"{element}: Terzaghi column, one step, plain iteration", fontsize=9)
        ax.set_xlabel("τ = α²M/(λ+2μ)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("asymptotic contraction factor ρ (>1: diverges)")
    axes[1].legend(fontsize=6.5, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


# -- 2. the stabilisation parameter L -----------------------------------------------------
FOOTING_GROUPS = ((0.01, 1e-3), (0.01, 1e-6), (1e-4, 1e-6))  # (S·μ, κμΔt/H²)
SCALES = (0.1, 0.25, 0.4, 0.5, 0.6, 0.75, 1.0, 1.5, 2.0)
RHO0 = (1e-1, 1e-2, 1e-3)


def stabilisation_rows() -> list[dict]:
    rows = []
    for element in ("P1", "P2"):
        for storage_mu, kdt in FOOTING_GROUPS:
            for acc in ("none", "anderson"):
                for s in SCALES:
                    sim, dt = cases.footing(scale=s, storage_mu=storage_mu, kappa_dt=kdt, element=element,
                                            coupling=cases.plain(acceleration=acc, rel_tol=1e-8, max_iterations=400))
                    o = cases.run_one_step(sim, dt)
                    rows.append(dict(study="footing", element=f"{element}-P1", storage_mu=storage_mu, kappa_dt=kdt,
                                     scale=s, rho0=1.0, stabilisation="cellwise", k_contrast=1.0, acceleration=acc,
                                     converged=o.converged, diverged=o.diverged, iterations=o.iterations,
                                     contraction=o.contraction))
    for rho0 in RHO0:
        for stab in ("global", "cellwise"):
            for acc in ("none", "anderson"):
                for kc in (1.0, 1e3):
                    sim = cases.damaged_band(rho0=rho0, stabilisation=stab, k_contrast=kc,
                                             coupling=cases.plain(acceleration=acc, rel_tol=1e-8, max_iterations=1000))
                    o = cases.run_one_step(sim, cases.BAND["dt"])
                    rows.append(dict(study="band", element="P1-P1", storage_mu=0.01, kappa_dt=1e-4, scale=1.0,
                                     rho0=rho0, stabilisation=stab, k_contrast=kc, acceleration=acc,
                                     converged=o.converged, diverged=o.diverged, iterations=o.iterations,
                                     contraction=o.contraction))
    return rows


def stabilisation_chart(rows: list[dict], path: Path) -> None:
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    colours = dict(zip(FOOTING_GROUPS, ("tab:blue", "tab:orange", "tab:green"), strict=True))
    for ax, element in zip(axes[:2], ("P1-P1", "P2-P1"), strict=True):
        for g in FOOTING_GROUPS:
            for acc, ls, mk in (("none", "-", "o"), ("anderson", "--", "s")):
                rs = [r for r in rows if r["study"] == "footing" and r["element"] == element
                      and (r["storage_mu"], r["kappa_dt"]) == g and r["acceleration"] == acc]
                ax.semilogy([r["scale"] for r in rs], [max(r["contraction"], 1e-4) for r in rs], ls, marker=mk,
                            color=colours[g], ms=4, mfc="none",
                            label=f"S·μ={g[0]:g}, κμΔt/H²={g[1]:g}, {'plain' if acc == 'none' else 'AA(5)'}")
        ax.axhline(1.0, color="grey", lw=0.8)
        ax.axvline(0.5, color="grey", lw=0.8, ls=":")
        ax.set_xlabel("L scale s in L = s·α²/(λ+μ)")
        ax.set_title(f"intact footing, {element}: lower bound s = 1/2 dotted", fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("contraction factor ρ (>1: diverges)")
    axes[0].legend(fontsize=6, loc="upper right")
    ax = axes[2]
    styles = {("global", "none"): ("tab:red", "o", "-"), ("global", "anderson"): ("tab:red", "s", "--"),
              ("cellwise", "none"): ("tab:blue", "o", "-"), ("cellwise", "anderson"): ("tab:blue", "s", "--")}
    for (stab, acc), (c, mk, ls) in styles.items():
        for kc, alpha in ((1.0, 0.45), (1e3, 1.0)):
            rs = [r for r in rows if r["study"] == "band" and r["stabilisation"] == stab
                  and r["acceleration"] == acc and r["k_contrast"] == kc]
            y = [r["iterations"] if r["converged"] else np.nan for r in rs]
            x = [r["rho0"] for r in rs]
            ax.loglog(x, y, ls, marker=mk, color=c, alpha=alpha, mfc="none",
                      label=f"{stab} L, {'plain' if acc == 'none' else 'AA(5)'}, k_f/k_r={kc:g}")
            fail = [r["rho0"] for r in rs if not r["converged"]]
            ax.loglog(fail, [1500] * len(fail), "x", color=c, alpha=alpha, ms=8)
    ax.axhline(1000, color="grey", lw=0.8, ls=":")
    ax.set_xlabel("band stiffness ratio ρ0")
    ax.set_ylabel("iterations to rel. 1e-8 (× at top: did not converge)")
    ax.set_title("damaged band, P1-P1, one step", fontsize=9)
    ax.invert_xaxis()
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=6, loc="center left")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


# -- 3. P1-P1 first-step overshoot --------------------------------------------------------
VARIANTS = (("P1-P1", "P1", 0.0), ("P2-P1", "P2", 0.0), ("P1-P1 + β factor 1", "P1", 1.0),
            ("P1-P1 + β factor 0.5 (1D β)", "P1", 0.5))


def overshoot_rows(rs) -> list[dict]:
    rows = []
    for label, element, stab in VARIANTS:
        for r in rs:
            sim, p = cases.first_step_profile(float(r), element=element, pressure_stabilisation=stab)
            rows.append(dict(variant=label, r=float(r), overshoot=cases.overshoot(p),
                             rise=cases.rise_toward_drained_face(sim, p)))
    return rows


def threshold_rows() -> list[dict]:
    ns = __import__("types").SimpleNamespace(first_step_profile=cases.first_step_profile,
                                             overshoot=cases.overshoot,
                                             rise_toward_drained_face=cases.rise_toward_drained_face)
    rows = []
    for label, element, stab in VARIANTS:
        for tol in (1e-2, 1e-3, 1e-6):
            rows.append(dict(variant=label, tolerance=tol,
                             threshold_r=p1p1.threshold(ns, element, stab, tol=tol, lo=1e-4, steps=22)))
    return rows


def overshoot_chart(rows: list[dict], thresholds: list[dict], path: Path) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    for (label, *_), c in zip(VARIANTS, ("tab:blue", "tab:green", "tab:orange", "tab:red"), strict=True):
        rs = [r for r in rows if r["variant"] == label]
        ax.loglog([r["r"] for r in rs], [max(r["overshoot"], 1e-8) for r in rs], "-o", color=c, ms=3, label=label)
        thr = next(t["threshold_r"] for t in thresholds if t["variant"] == label and t["tolerance"] == 1e-3)
        if thr > 0:
            ax.axvline(thr, color=c, lw=0.8, ls=":")
    ax.axhline(1e-3, color="grey", lw=0.8, ls="--", label="tolerance 1e-3 p0 (thresholds dotted)")
    for x, lab in ((0.25, "1D P1-P1: 1/4"), (1 / 6, "1D P2-P1: 1/6")):
        ax.annotate(lab, (x, 2e-8), rotation=90, fontsize=6, color="grey", xytext=(2, 0), textcoords="offset points")
        ax.axvline(x, color="grey", lw=0.5)
    ax.set_xlabel("r = c_v Δt / h²  (h = 1/20, right triangles)")
    ax.set_ylabel("overshoot max p/p0 − 1 (floored at 1e-8)")
    ax.set_title("Terzaghi first step from rest, 1/M = 0, α = 1, monolithic", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=DOCS)
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()

    taus = sorted({0.1, 0.5, 0.9, 1.5, 5.0, 50.0, *np.round(np.logspace(-1, 2, 13), 4)})
    rows = split_rows(taus)
    _write_csv(args.out / "split-contraction-vs-tau.csv", rows,
               f"Terzaghi column (20 cells), one step from rest, kappa*M*dt/H^2 = {SPLIT_DT:g}, plain iteration; "
               "tau = alpha^2 M/(lambda + 2 mu); contraction = asymptotic ratio of pressure-change RMS")
    split_chart(rows, args.out / "split-contraction-vs-tau.png")
    print(f"splits: {len(rows)} runs, {time.perf_counter() - t0:.0f} s", flush=True)

    rows = stabilisation_rows()
    _write_csv(args.out / "stabilisation-L.csv", rows,
               "footing: L = scale*alpha^2/(lambda+mu); band: L = alpha^2/(rho*K_3D) cellwise or "
               "alpha_r^2/K_3D global; one step from rest, rel. tol 1e-8 (footing cap 400, band cap 1000)")
    stabilisation_chart(rows, args.out / "stabilisation-L.png")
    print(f"stabilisation: {len(rows)} runs, {time.perf_counter() - t0:.0f} s", flush=True)

    rows = overshoot_rows(np.logspace(-4, 1, 26))
    thresholds = threshold_rows()
    _write_csv(args.out / "p1p1-overshoot.csv", rows,
               "Terzaghi first step from rest, h = 1/20, 1/M = 0, alpha = 1, monolithic; overshoot = max p/p0 - 1; "
               "rise = largest increase of p/p0 toward the drained top along a vertical node line")
    _write_csv(args.out / "p1p1-thresholds.csv", thresholds,
               "smallest r = c_v dt/h^2 with overshoot <= tol and rise <= tol (bisection in log r); "
               "0 = monotone down to r = 1e-4")
    overshoot_chart(rows, thresholds, args.out / "p1p1-overshoot.png")
    for t in thresholds:
        print(f"  threshold {t['variant']:<28} tol {t['tolerance']:g}: r = {t['threshold_r']:.4f}")
    print(f"total {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
