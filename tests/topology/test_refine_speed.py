"""Cost levers of the crack-tip refinement."""

from __future__ import annotations

import numpy as np
import pytest

from topology.refine import ahead_points


def test_ahead_track_follows_the_damage_behind_each_tip():
    # two tips of a straight crack along x = y, damage behind each
    s = np.linspace(-1.0, 1.0, 41)
    crack = np.stack([s, s], axis=1) / np.sqrt(2)
    tips = np.array([[0.75, 0.75], [-0.75, -0.75]])
    track = ahead_points(tips, crack[np.abs(s) < 1.0], gap=0.1, reach=0.4, length=0.5, spacing=0.1)
    assert track.shape == (10, 2)
    # every point lies on the crack's line (the direction of growth), beyond its tip
    np.testing.assert_allclose(track[:, 0], track[:, 1], atol=1e-12)
    assert np.all(np.abs(track[:, 0]) > 0.75)
    assert np.abs(track[:, 0]).max() == pytest.approx(0.75 + 0.5 / np.sqrt(2), rel=1e-12)
    # no damage behind: no track
    assert ahead_points(tips, np.empty((0, 2)), gap=0.1, reach=0.4, length=0.5, spacing=0.1).shape == (0, 2)
