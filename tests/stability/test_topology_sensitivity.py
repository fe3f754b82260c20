"""How the topology controller's critical pressure and crack path depend on the mesh and on δ.

The set-ups and measures are those of ``benchmarks/topology_sensitivity.py`` (loaded by path),
which writes ``docs/topology-sensitivity.{csv,png}``; the "measured" values quoted in the
comments are from that CSV (section 6 of ``docs/stability-and-cost.md``).

* p_c of the pressurised crack (a = 0.4 m, κ_δ = c·G_c/δ, c = 0.59) against the tip size h at
  fixed δ, against the position of the tip within a cell, and against δ/a at δ/h = 4;
* the δ/a trend against an independent reference: the same criterion applied to the exact
  (Westergaard) field of a sharp crack, no FE;
* (slow) the crack path under uniaxial compression against the tip size.

Why 2 % for the mesh: the physics the study resolves is the δ/a dependence, 9 % over
0.03 ≤ δ/a ≤ 0.2; a mesh effect of at most about a quarter of it (2 %) keeps that trend
resolvable. The grid-phase scatter (the tip moved by a fraction of a cell, which is also a
mesh change) is the floor: 1.2 % (δ/h = 4) and 1.0 % (δ/h = 8) max − min in the chart.
"""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from topology import CALIBRATION_C

_PATH = Path(__file__).resolve().parents[2] / "benchmarks" / "topology_sensitivity.py"


def _load_benchmark():
    spec = importlib.util.spec_from_file_location("topology_sensitivity_bench", _PATH)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up while the class is built
    spec.loader.exec_module(mod)
    return mod


BENCH = _load_benchmark()
A = BENCH.A
#: δ/a ends and middle of the sweep (8/N: the tip on a grid node, see the benchmark)
SWEEP = (8 / 267, 8 / 128, 8 / 40)
#: largest mesh-induced change of p_c accepted at fixed δ (module docstring)
MESH_TOL = 0.02


@pytest.fixture(scope="module")
def tip_sizes():
    """p_c at δ/a = 0.2 (the cheapest end of the range) for h = δ/2, δ/4, δ/8."""
    delta = SWEEP[-1] * A
    return {n: BENCH.critical_pressure_run(study="pc-h", delta=delta, h=delta / n) for n in (2, 4, 8)}


@pytest.fixture(scope="module")
def sweep(tip_sizes):
    """p_c/p_LEFM at δ/h = 4 for the three δ/a of SWEEP."""
    runs = {SWEEP[-1]: tip_sizes[4]}
    for x in SWEEP[:-1]:
        runs[x] = BENCH.critical_pressure_run(study="pc-delta", delta=x * A, h=x * A / 4)
    return {x: runs[x] for x in SWEEP}


def test_p_c_is_mesh_converged_at_fixed_delta(tip_sizes):
    p2, p4, p8 = (tip_sizes[n].p_c for n in (2, 4, 8))
    # MESH_TOL (module docstring); measured 0.7 % here (0.07 % at δ/a = 1/16, 1.4 % at 1/8)
    assert abs(p8 / p4 - 1) < MESH_TOL, f"h = δ/4 → δ/8 changes p_c by {100 * (p8 / p4 - 1):.2f} %"
    # resolving power: δ/h = 2 resolves πδ²/4 with about six cells and is 8–10 % low in the
    # chart at every δ/a, far outside MESH_TOL; a measure that could not see it would be useless
    assert p2 / p4 < 1 - 2 * MESH_TOL, f"h = δ/2 gives {p2 / p4:.4f} of the δ/4 value"


def test_p_c_barely_moves_with_the_tip_position_in_the_cell(sweep):
    """The tip moved by ¼, ½, ¾ of a tip-cell leg (a → a + φh/2) at δ/a = 0.2, δ/h = 4."""
    x = SWEEP[-1]
    ratios = [sweep[x].ratio] + [
        BENCH.critical_pressure_run(study="pc-phase", delta=x * A, h=x * A / 4, phase=phi).ratio
        for phi in (0.25, 0.5, 0.75)]
    spread = max(ratios) - min(ratios)
    # MESH_TOL: moving the tip within a cell is a mesh change at fixed δ; measured spread 1.2 %
    # at δ/a = 1/16 (0.9893 … 1.0013). The staircase of the stadium's discrete end is what moves
    assert spread < MESH_TOL, f"p_c/p_LEFM over the tip positions: {np.round(ratios, 4)}"


def test_p_c_within_10_percent_of_griffith_over_the_delta_range(sweep):
    # 10 %: the Griffith tolerance of tests/topology/test_griffith.py (the issue's), now over
    # 0.03 ≤ δ/a ≤ 0.2 instead of three crack lengths at one δ; measured 0.962 … 1.053
    for x, run in sweep.items():
        assert run.ratio == pytest.approx(1.0, abs=0.10), f"δ/a = {x:.3f}: p_c/p_LEFM = {run.ratio:.4f}"


def test_delta_trend_has_the_sign_of_the_sharp_crack_theory(sweep):
    """With a fixed c, p_c/p_LEFM rises with δ/a, as the exact sharp-crack field predicts.

    Near the tip of the pressurised crack the stress is the K-field plus −p·I (the faces carry
    p); at the distance ~δ where the criterion samples it, that term lowers −D_T J by a relative
    amount of order √(δ/a), so p_c/p_LEFM rises with δ/a at fixed c and does not tend to 1 as
    δ/a → 0 but to √(c/c_s) (c_s = 0.763 for the sharp tip, two tips sharing πδ²/4).
    """
    x = np.array(SWEEP)
    fe = np.array([sweep[v].ratio for v in SWEEP])
    sharp = np.array([BENCH.sharp_crack_ratio(v, c=CALIBRATION_C) for v in SWEEP])
    rate_fe = np.polyfit(np.log(x), np.log(fe), 1)[0]
    rate_sharp = np.polyfit(np.log(x), np.log(sharp), 1)[0]
    assert rate_sharp > 0, f"sharp-crack reference: {sharp}"
    assert rate_fe > 0, f"FE: p_c/p_LEFM = {fe} at δ/a = {x}"
    # the rise is larger than the mesh floor (MESH_TOL), so its sign is not grid noise;
    # measured +9.1 % (FE) and +19 % (sharp crack) from δ/a = 0.03 to 0.2
    assert fe[-1] - fe[0] > MESH_TOL
    # the δ/a → 0 limit lies below LEFM: the √(δ/a) fit's intercept (measured 0.916, from the
    # seven-point sweep of the chart) and the sharp-crack limit √(c/c_s) = 0.879 are both < 1
    # by more than the mesh floor
    slope, intercept = np.polyfit(np.sqrt(x), fe, 1)
    assert slope > 0, f"fit {intercept:.4f} + {slope:.4f}√(δ/a)"
    assert intercept < 1 - MESH_TOL, f"fit {intercept:.4f} + {slope:.4f}√(δ/a)"
    limit = BENCH.sharp_crack_ratio(1e-4, c=CALIBRATION_C)
    c_s = math.sqrt(2) * 0.5397  # tests/topology/test_griffith.py: 0.5397 for one tip alone
    assert limit == pytest.approx(math.sqrt(CALIBRATION_C / c_s), rel=0.02)
