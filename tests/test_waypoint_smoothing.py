"""The velocity and acceleration a chunk's waypoints are passed with: a local quadratic fit, and the shortcut for
evenly spaced rows (fixed matrices) that must give the same numbers as fitting each row."""

from __future__ import annotations

import numpy as np
import pytest

from ssm_vla_policy.execution.trajectory import _fitted_derivatives, _local_derivatives

DOFS = 7


def _quadratic(times: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    a, b, c = np.random.default_rng(seed).normal(size=(3, DOFS))
    return a + b * times[:, None] + c * times[:, None] ** 2, b + 2 * c * times[:, None], np.broadcast_to(2 * c, (len(times), DOFS))


@pytest.mark.parametrize("seed", range(40))
def test_evenly_spaced_rows_give_the_same_fit_as_solving_each_row(seed):
    rng = np.random.default_rng(seed)
    count, half = int(rng.integers(3, 25)), int(rng.integers(1, 7))
    spacing, start = float(rng.uniform(0.005, 0.2)), float(rng.uniform(-0.1, 1.0))
    times = start + np.arange(count) * spacing
    points = rng.normal(scale=0.5, size=(count, DOFS))
    velocity, acceleration = _local_derivatives(times, points, half)
    expected_velocity, expected_acceleration = _fitted_derivatives(times, points, half)
    np.testing.assert_allclose(velocity, expected_velocity, rtol=1e-7, atol=1e-7 / spacing)
    np.testing.assert_allclose(acceleration, expected_acceleration, rtol=1e-7, atol=1e-7 / spacing**2)


@pytest.mark.parametrize("times", [np.arange(10) * 0.1 + 0.003, np.array([0.0, 0.02, 0.05, 0.09, 0.1, 0.16, 0.2])],
                         ids=["even", "uneven"])
def test_a_quadratic_chunk_gets_its_own_velocity_and_acceleration(times):
    points, velocity, acceleration = _quadratic(times, seed=3)
    got_velocity, got_acceleration = _local_derivatives(times, points, 2)
    np.testing.assert_allclose(got_velocity, velocity, atol=1e-8)
    np.testing.assert_allclose(got_acceleration, acceleration, atol=1e-6)


def test_unevenly_spaced_rows_are_fitted_row_by_row():
    times = np.array([0.0, 0.02, 0.05, 0.09, 0.1, 0.16, 0.2])
    points = np.random.default_rng(1).normal(size=(len(times), DOFS))
    for got, expected in zip(_local_derivatives(times, points, 1), _fitted_derivatives(times, points, 1)):
        np.testing.assert_array_equal(got, expected)
