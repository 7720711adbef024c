"""Share of a method's points in space the GT never observed: hand case, naive reference, margin."""

import numpy as np
import pytest

from denserradar.geometry.grid import RadarGrid
from denserradar.metrics.observed import unobserved_share


def tiny_grid():
    return RadarGrid.uniform(n_range=20, range_step_m=0.5, n_elevation=4, elevation_step_deg=4.0, n_azimuth=6,
                             azimuth_step_deg=4.0, n_doppler=2, doppler_step_mps=0.5)


def test_hand_case_and_occupied_voxels_count_as_observed():
    g = tiny_grid()
    vis = np.full(g.spatial_shape[1:], 10)  # every ray observed up to range cell 10
    cells = np.array([[3, 1, 2], [9, 1, 2], [10, 1, 2], [15, 2, 3]])  # the last two beyond
    xyz = g.index_to_cartesian(cells)
    share, n = unobserved_share(xyz, vis, g)
    assert (share, n) == (0.5, 4)
    share, _ = unobserved_share(xyz, vis, g, occupied=np.array([[10, 1, 2]]))  # a return there: observed
    assert share == 0.25
    share, _ = unobserved_share(xyz, vis, g, margin_bins=5)  # only cell 15 is >= 5 cells past cell 10
    assert share == 0.25
    outside = np.array([[0.0, 0.0, 50.0]])  # straight up: outside the grid's elevation span
    assert unobserved_share(outside, vis, g)[1] == 0 and np.isnan(unobserved_share(outside, vis, g)[0])
    with pytest.raises(ValueError, match="visible_until"):
        unobserved_share(xyz, vis[:, :3], g)


def test_matches_a_naive_loop():
    g = tiny_grid()
    rng = np.random.default_rng(0)
    vis = rng.integers(0, 21, size=g.spatial_shape[1:])
    cells = np.stack([rng.integers(1 if i == 0 else 0, n, 200) for i, n in enumerate(g.spatial_shape)], axis=1)
    xyz = g.index_to_cartesian(cells)
    naive = np.mean([r >= vis[e, a] for r, e, a in cells])
    share, n = unobserved_share(xyz, vis, g)
    assert n == 200 and share == pytest.approx(naive)
