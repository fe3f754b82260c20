"""Anderson/IQN-ILS against a direct least-squares reference.

The implementation keeps the Gram matrix up to date one row per iteration and may weight
the fit instead of scaling the vectors; both must reproduce the textbook iteration
x^{k+1} = H(x^k) + W c, c = argmin ‖V c + r_k‖ over the last ``depth`` differences, taken
on the scaled vectors.
"""

from __future__ import annotations

import numpy as np
import pytest

from coupler.acceleration import Anderson


def _linear_map(rng, n_p=30, n_s=40):
    """H(x) = A x + b, a contraction, on two blocks whose magnitudes differ by 1e6."""
    n = n_p + n_s
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    A = Q @ np.diag(rng.uniform(0.3, 0.95, n)) @ Q.T
    scale = np.concatenate([np.full(n_p, 1e6), np.full(n_s, 1.0)])
    A = scale[:, None] * A / scale[None, :]  # same contraction in the scaled variables
    b = scale * rng.standard_normal(n)
    return (lambda x: A @ x + b), scale


def _reference(H, x, scale, depth, n_it):
    """IQN-ILS on the scaled vectors with numpy's least squares."""
    xs, out, R, Hs = x / scale, [], [], []
    for _ in range(n_it):
        hs = H(xs * scale) / scale
        r = hs - xs
        R.append(r)
        Hs.append(hs)
        if len(R) == 1:
            xs = hs
        else:
            V = np.diff(np.array(R[-depth - 1:]), axis=0).T
            W = np.diff(np.array(Hs[-depth - 1:]), axis=0).T
            c = np.linalg.lstsq(V, -r, rcond=None)[0]
            xs = hs + W @ c
        out.append(xs * scale)
    return out


@pytest.mark.parametrize("weighted", [True, False], ids=["weights", "scaled-vectors"])
def test_anderson_matches_least_squares_reference(rng, weighted):
    H, scale = _linear_map(rng)
    depth, n_it = 3, 10  # the ring wraps after 3 columns
    x0 = scale * rng.standard_normal(scale.size)
    ref = _reference(H, x0, scale, depth, n_it)
    acc = Anderson(depth=depth)
    acc.start_step()
    x = x0
    for k in range(n_it):
        hx = H(x)
        x = acc.update(x, hx, weights=1.0 / scale) if weighted else acc.update(x / scale, hx / scale) * scale
        # normal equations of a well-conditioned 70×3 problem (κ(G) ≲ 1e4 here) against
        # lstsq's QR: agreement to ~1e-10 of the iterate's size
        np.testing.assert_allclose(x, ref[k], rtol=0, atol=1e-9 * np.abs(ref[k]).max(), err_msg=f"iteration {k}")


def test_weights_are_refused_with_reuse():
    acc = Anderson(depth=3, reuse=1)
    acc.start_step()
    x = np.ones(4)
    with pytest.raises(ValueError, match="weights need reuse = 0"):
        acc.update(x, 2 * x, weights=np.ones(4))


def test_block_weights_give_the_iteration_of_the_weight_vector(rng):
    # the coupler passes one weight per block; the weighted inner products are then summed block
    # by block, the same sums in another order, so the iterates agree to rounding (1e-12 of the
    # iterate: ~1e4 × eps through a least-squares fit with κ(G) ≲ 1e4)
    from coupler.acceleration import BlockWeights

    H, scale = _linear_map(rng)
    blocks = BlockWeights(stops=(30, 70), values=(1.0 / 1e6, 1.0))
    runs = []
    for weights in (1.0 / scale, blocks):
        acc = Anderson(depth=3)
        acc.start_step()
        x, xs = scale * np.ones(scale.size), []
        for _ in range(6):
            x = acc.update(x, H(x), weights=weights)
            xs.append(x)
        runs.append(xs)
    for a, b in zip(*runs, strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * np.abs(a).max())
    with pytest.raises(ValueError, match="blocks end at 70"):
        blocks.multiply(np.ones(5))


def _mandel_run(make_mandel, acceleration, iterate):
    from coupler import CouplingSettings

    sim, *_ = make_mandel(h=2.0, coupling=CouplingSettings(acceleration=acceleration, rel_tol=1e-10,
                                                           iterate=iterate))
    sim.run(times=np.linspace(sim.time, 10.0, 11)[1:])
    return sim


def test_pressure_iterate_reaches_the_stacked_solution(make_mandel):
    # the same fixed point, the loop cut elsewhere: both stop within rel. tol 1e-10 of it, so
    # they agree to a few 1e-10 of the pressure (1e-8 leaves room for the accumulation over
    # 10 steps, still 6 orders below Mandel's 2 % discretisation error)
    stacked = _mandel_run(make_mandel, "anderson", "stacked")
    pressure = _mandel_run(make_mandel, "anderson", "pressure")
    p_s, p_p = stacked.field("pressure"), pressure.field("pressure")
    assert np.abs(p_p - p_s).max() <= 1e-8 * np.abs(p_s).max()
    u_s, u_p = stacked.field("displacement"), pressure.field("displacement")
    assert np.abs(u_p - u_s).max() <= 1e-8 * np.abs(u_s).max()


def test_anderson_on_the_pressure_cuts_iterations_by_1_5(make_mandel):
    # issue 2's requirement holds for the one-block iterate too (measured 1.9×)
    plain = sum(_mandel_run(make_mandel, "none", "pressure").iterations)
    anderson = sum(_mandel_run(make_mandel, "anderson", "pressure").iterations)
    assert plain >= 1.5 * anderson


def test_unknown_iterate_is_refused():
    from coupler import CouplingSettings

    with pytest.raises(ValueError, match=r"coupling\.iterate = 'sigma'"):
        CouplingSettings(iterate="sigma")
