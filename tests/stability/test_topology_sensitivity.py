"""How the topology controller's critical pressure and crack path depend on the mesh and on δ.

The set-ups and measures are those of ``benchmarks/topology_sensitivity.py`` (loaded by path),
which writes ``docs/topology-sensitivity.{csv,png}``; the "measured" values quoted in the
comments are from that CSV (section 6 of ``docs/stability-and-cost.md``).

* p_c of the pressurised crack (a = 0.4 m, κ_δ = c·G_c/δ, c = 0.59) against the tip size h at
  fixed δ, against the position of the tip within a cell, and against δ/a at δ/h = 4;
* the δ/a trend against an independent reference: the same criterion applied to the exact
  (Westergaard) field of a sharp crack, no FE;
* (slow) the crack path under uniaxial compression against the tip size and against δ.

Why 3 % for the mesh (MESH_TOL): the physics the study resolves is the δ/a dependence, a rise of
9 % over 0.03 ≤ δ/a ≤ 0.2. Mesh noise of half that rise (4.5 %) at one point could flip the sign
of the three-point fit below, so mesh effects at fixed δ must stay under it with a margin: a
third of the rise, 3 %. Measured in the chart: h = δ/4 → δ/8 changes p_c by 0.07–1.4 %; moving
the tip within a cell (also a mesh change at fixed δ) by 1.2–2.4 % at δ/h = 4 and 1.0 % at
δ/h = 8 (max − min over four positions).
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
MESH_TOL = 0.03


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
    # chart at every δ/a (10.3 % here), outside 2·MESH_TOL; a measure blind to it would be useless
    assert p2 / p4 < 1 - 2 * MESH_TOL, f"h = δ/2 gives {p2 / p4:.4f} of the δ/4 value"


def test_p_c_barely_moves_with_the_tip_position_in_the_cell(sweep):
    """The tip moved by ¼, ½, ¾ of a tip-cell leg (a → a + φh/2) at δ/a = 0.2, δ/h = 4."""
    x = SWEEP[-1]
    ratios = [sweep[x].ratio] + [
        BENCH.critical_pressure_run(study="pc-phase", delta=x * A, h=x * A / 4, phase=phi).ratio
        for phi in (0.25, 0.5, 0.75)]
    spread = max(ratios) - min(ratios)
    # MESH_TOL: moving the tip within a cell is a mesh change at fixed δ; measured spread 2.4 %
    # here (1.038 … 1.062; 1.2 % at δ/a = 1/16). The staircase of the stadium's discrete end moves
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
    # the rise is larger than the mesh tolerance, so its sign is not grid noise; measured 0.091
    # (FE, fitted exponent 0.047) and 0.19 (sharp crack, 0.093) from δ/a = 0.03 to 0.2
    assert fe[-1] - fe[0] > MESH_TOL
    # the δ/a → 0 limit lies below LEFM: the √(δ/a) fit's intercept (measured 0.913 here, 0.916
    # over the seven points of the chart) and the sharp-crack limit √(c/c_s) = 0.879 are both
    # below 1 by more than the mesh tolerance
    slope, intercept = np.polyfit(np.sqrt(x), fe, 1)
    assert slope > 0, f"fit {intercept:.4f} + {slope:.4f}√(δ/a)"
    assert intercept < 1 - MESH_TOL, f"fit {intercept:.4f} + {slope:.4f}√(δ/a)"
    limit = BENCH.sharp_crack_ratio(1e-4, c=CALIBRATION_C)
    c_s = math.sqrt(2) * 0.5397  # tests/topology/test_griffith.py: 0.5397 for one tip alone
    assert limit == pytest.approx(math.sqrt(CALIBRATION_C / c_s), rel=0.02)


# ---------------------------------------------------------------------------------------------
# crack path (slow): the 30° fault under uniaxial vertical compression turns toward the vertical
# ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def paths():
    """Grown paths, δ/h = 4 at δ = 5 cm (the orientation test's mesh) and 10 cm, and δ/8 at 10 cm."""
    return {(d, n): BENCH.grow(study="path", delta=d, h=d / n, stress=BENCH.UNIAXIAL, growth=BENCH.GROWTH)
            for d, n in ((0.05, 4), (0.1, 4), (0.1, 8))}


def _check_same_path(run, ref):
    """Angles within the band's own angular resolution, paths within the inclusion radii."""
    tol_angle = BENCH.angle_resolution(max(run.delta, ref.delta))
    tol_path = (run.delta + ref.delta) / 2
    for side in (1, -1):
        d_angle = abs(run.angle_far_deg[side] - ref.angle_far_deg[side])
        assert d_angle < tol_angle, (f"wing {side}: {run.angle_far_deg[side]:.1f}° against "
                                     f"{ref.angle_far_deg[side]:.1f}° (limit ±{tol_angle:.1f}°)")
        dev = BENCH.path_deviation(run.path[side], ref.path[side])
        assert dev < tol_path, f"wing {side}: paths {dev:.3f} m apart (limit {tol_path:.3f} m)"


def _check_turned_and_symmetric(run):
    for side in (1, -1):
        assert run.cells_far[side] > 100, f"wing {side}: too little growth ({run.cells_far[side]} cells)"
        # the orientation test's criterion (tests/topology/test_orientation.py)
        assert 90 - abs(run.angle_far_deg[side]) < 15.0, f"wing {side}: {run.angle_far_deg[side]:.1f}°"
    # the set-up and the structured mesh are symmetric under a 180° rotation, so the wings must
    # agree to the angular resolution; measured ≤ 0.2° at δ/h ≥ 4 (4.4° at δ/2, which this catches)
    wings = abs(run.angle_far_deg[1] - run.angle_far_deg[-1])
    assert wings < BENCH.angle_resolution(run.delta), f"wings differ by {wings:.2f}°"


@pytest.mark.slow
def test_path_against_the_tip_size(paths):
    """δ = 10 cm, tip size δ/4 → δ/8: the direction changes by less than the band defines it.

    Tolerances: atan(δ/(2L)) = 5.2° (L = 0.55 m per wing beyond 0.1 m) for the angle, because a
    band of width δ and length L has its axis only to within its half-width over that length;
    (δ + δ)/2 for the path, because each path is a chain of inclusions of diameter δ, located to
    their radius. Measured: 2.8° and 5.9 cm (the chart: 1.7° and 1.7 cm at δ = 5 cm).
    """
    fine, ref = paths[(0.1, 8)], paths[(0.1, 4)]
    for run in (ref, fine):
        _check_turned_and_symmetric(run)
    _check_same_path(fine, ref)


@pytest.mark.slow
def test_path_against_the_band_width(paths):
    """δ = 5 cm and 10 cm at δ/h = 4 turn the same way (tolerances as above, with the larger δ).

    Measured: 1.0° and 3.7 cm apart. The lateral offset of the turned part from the tip (how
    far the crack runs sideways before it turns) grows with δ by about 0.4δ (0.080, 0.100,
    0.109 m at δ = 2.5, 5, 10 cm in the chart); LEFM has no δ, so that part is the model's.
    """
    small, large = paths[(0.05, 4)], paths[(0.1, 4)]
    _check_turned_and_symmetric(small)
    _check_same_path(large, small)
    off = [BENCH.lateral_offset(run.path[1], 1) for run in (small, large)]
    # the offset differs by less than the difference of the inclusion radii plus one mesh cell
    # of the coarser run (h = 2.5 cm): a δ-scale effect, not a change of the path
    assert abs(off[1] - off[0]) < (large.delta - small.delta) / 2 + large.h, f"offsets {off}"
