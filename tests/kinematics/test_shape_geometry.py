"""Geometry behind the shape picture (cathsense.viz.shape_plot) against the driving map.

A cable hole at (r, φ) of a non-twisting constant-curvature unit traces a circular
arc of radius L/β − r·cos(α − φ), so the drawn cable is shorter than the straight
robot's by exactly the pull s_ij of PHYSICS.md §2.
"""

from __future__ import annotations

import math

import numpy as np

from cathsense.kinematics import cable_pulls, forward
from cathsense.robot import load_robot
from cathsense.viz.shape_plot import cable_paths, disk_circles, disk_poses
from tests.tolerances import EXACT

ROBOT3 = load_robot("article-3unit")
Q = np.array([[0.3, 0.5], [2.0, 0.8], [-1.2, 1.1]])


def test_drawn_cables_are_shortened_by_the_pulls() -> None:
    n = 40
    paths = cable_paths(ROBOT3, Q, samples_per_unit=n)
    s = cable_pulls(ROBOT3, Q)
    for i, path in enumerate(paths):
        assert path.shape == (3, (i + 1) * n + 1, 3)
        unit = ROBOT3.units[i]
        for j, phi in enumerate(unit.hole_angles):
            drawn = np.linalg.norm(np.diff(path[j], axis=0), axis=1).sum()
            # chords of the hole arcs: n·2ρ_k·sin(β_k / 2n) per unit k ≤ i
            chords = 0.0
            for k in range(i + 1):
                a, b = Q[k]
                rho = ROBOT3.units[k].length / b - unit.hole_radius * math.cos(a - phi)
                chords += n * 2 * rho * math.sin(b / (2 * n))
            assert abs(drawn - chords) <= EXACT
            # and the arcs themselves are the straight length minus the pull
            arcs = 0.0
            for k in range(i + 1):
                a, b = Q[k]
                rho = ROBOT3.units[k].length / b - unit.hole_radius * math.cos(a - phi)
                arcs += rho * b
            straight = ROBOT3.lengths[: i + 1].sum()
            assert abs((straight - arcs) - s[i, j]) <= EXACT


def test_disks_sit_on_the_frames() -> None:
    poses = disk_poses(ROBOT3, Q)
    assert poses.shape == (1 + 3 * 20, 4, 4)
    T = forward(ROBOT3, Q)
    for i in range(4):
        # the base disk, then every unit's 20th disk is its end disk {i}
        np.testing.assert_allclose(poses[20 * i], T[i], atol=EXACT)
    rims = disk_circles(ROBOT3, Q)
    radius = ROBOT3.units[0].disk_diameter / 2
    centred = rims - poses[:, None, :3, 3]
    np.testing.assert_allclose(np.linalg.norm(centred, axis=-1), radius, rtol=EXACT)
    # rims lie in their disk's plane (⊥ the backbone tangent z)
    np.testing.assert_allclose(np.einsum("dsi,di->ds", centred, poses[:, :3, 2]), 0.0, atol=EXACT)
