"""Where a new crack could open: the contact gate and D_T F in regions of a saved topology state.

Usage::

    python benchmarks/profile_scene.py --scene stratified_case2 --steps 89 --from-step 88 --save-state S.pkl
    python benchmarks/open_crack_gate.py --load-state S.pkl --region X0 X1 Y0 Y1 [--region ...]

For the intact cells of each axis-aligned region [m] of a state saved by
``benchmarks/profile_scene.py``, prints the cell pore pressure (median, max), the contact gate
λ_max(Ce + σ0) + (1 − α)p of ``topology.contact`` (positive: a crack there would open, the pore
pressure exceeding the total normal stress across it) and the topological derivative D_T F of the
controller (negative: a nucleation candidate). Used for the §6.2 nucleations away from the main
crack (docs/paper-reproduction.md).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--load-state", type=Path, required=True, help="a state saved by profile_scene.py")
    ap.add_argument("--region", type=float, nargs=4, action="append", required=True,
                    metavar=("X0", "X1", "Y0", "Y1"), help="axis-aligned region [m]")
    args = ap.parse_args(argv)
    for x0, x1, y0, y1 in args.region:
        if not (x0 < x1 and y0 < y1):
            ap.error(f"--region {x0} {x1} {y0} {y1}: need X0 < X1 and Y0 < Y1")
    from profile_scene import load_state

    from topology.contact import _insitu, effective_stress, max_principal

    _, ctl = load_state(args.load_state)
    sim = ctl.simulation
    c, mat, dmg = sim.domain.centroids, sim.material, ctl._damage
    p = ctl._cell_pressure(sim.mechanics.get("pressure"))
    sig = effective_stress(sim.mechanics.get("strain"), lam=mat.lam, mu=mat.mu, insitu_stress=_insitu(ctl))
    gate = max_principal(sig) + (1.0 - mat.alpha) * p
    td = ctl.topological_derivative()
    print(f"t = {sim.time / 3600:.2f} h, well pressure {ctl._well_pressure(sim.time) / 1e6:.2f} MPa, "
          f"{len(ctl.events)} events, {sim.domain.n_cells} cells")
    for x0, x1, y0, y1 in args.region:
        m = (c[:, 0] >= x0) & (c[:, 0] <= x1) & (c[:, 1] >= y0) & (c[:, 1] <= y1) & ~dmg
        if not m.any():
            print(f"[{x0}, {x1}] × [{y0}, {y1}] m: no intact cell")
            continue
        print(f"[{x0}, {x1}] × [{y0}, {y1}] m: {int(m.sum())} intact cells; pore pressure median "
              f"{np.median(p[m]) / 1e6:.2f} MPa, max {p[m].max() / 1e6:.2f} MPa; "
              f"gate max {gate[m].max() / 1e6:.2f} MPa, > 0 in {np.mean(gate[m] > 0):.1%}; "
              f"D_T F min {td[m].min():.3g} J/m³, < 0 in {np.mean(td[m] < 0):.2%}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
