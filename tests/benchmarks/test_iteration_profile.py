"""``benchmarks/iteration_profile.py``'s floor lines (the issue-2 argument that the 10 % target is
out of reach) time the bare products on the components' own operators: on a small Mandel mesh
the floor must leave every operator and field of the simulation unchanged (it reads, it does not
step), and the rendered line must compare the floor with the budget the target leaves."""

from __future__ import annotations

import numpy as np


def test_floor_reads_the_operators_without_changing_the_run(script):
    ip = script("iteration_profile")
    sim = ip.build(60)
    sim.step(25.0)
    p, u = sim.field("pressure").copy(), sim.field("displacement").copy()
    products, anderson = ip.product_floor(sim, trials=3)
    assert np.isfinite(products)  # CPU ms; may round to 0 on a mesh this small
    assert np.isfinite(anderson)
    assert np.array_equal(sim.field("pressure"), p)
    assert np.array_equal(sim.field("displacement"), u)
    # the next step is the one the run would have taken without the floor measured
    twin = ip.build(60)
    twin.step(25.0)
    sim.step(25.0)
    twin.step(25.0)
    np.testing.assert_array_equal(sim.field("pressure"), twin.field("pressure"))

    row = {"unknowns": 1000, ip.LABELS[0]: 9.0, "all but linear solves": 3.0, ip.ACC_ROW: 0.5,
           **{k: 0.5 for k in ip.SPMV_ROWS}, "nonzeros: mechanics right-hand side": 10**6,
           ip.FLOOR_ROW: 1.5, ip.FLOOR_ACC_ROW: 0.2}
    lines = ip.bounds([row])
    assert "**not met**, 2.00 ms over." in lines[1]
    assert "together 1.70 ms, 170 % of the budget" in lines[2]
