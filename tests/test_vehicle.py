"""Tests of the kinematic car against closed-form circular-arc geometry.

The expected values are written from geometry, independently of the kernel:
with ``t = tan(delta)``, ``sin(2 atan(t / 2)) = 4 t / (4 + t**2)``, so the
turning radius is ``L (4 + t**2) / (4 t)`` and the heading rate
``(v / L) 4 t / (4 + t**2)``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from emcsim.control.vehicle import rollout, step, turning_radius

L = 0.033
V = 0.2
DT = 0.1


def _sin2beta(delta: float) -> float:
    """sin(2 atan(tan(delta) / 2)) by the double-angle identity."""
    t = math.tan(delta)
    return 4.0 * t / (4.0 + t * t)


def _radius(delta: float, wheelbase: float) -> float:
    """Signed turning radius L / sin(2 beta) (positive = left turn)."""
    return wheelbase / _sin2beta(delta)


@pytest.mark.parametrize("delta", [0.34, -0.34, 0.1, -0.05, 0.8, 1e-3])
@pytest.mark.parametrize("theta0", [0.0, 0.7, -2.4])
def test_constant_steering_traces_a_circle(delta: float, theta0: float) -> None:
    x0, y0 = 0.3, 0.6
    H = 40
    poses = rollout(np.array([x0, y0, theta0]), np.full(H, delta), V, L, DT)
    R = _radius(delta, L)
    # Centre: R to the left of the heading (R < 0 puts it on the right).
    cx = x0 - R * math.sin(theta0)
    cy = y0 + R * math.cos(theta0)
    assert math.hypot(cx - x0, cy - y0) == pytest.approx(abs(R), abs=1e-12)
    dist = np.hypot(poses[:, 0] - cx, poses[:, 1] - cy)
    np.testing.assert_allclose(dist, abs(R), rtol=0, atol=1e-9)
    # The heading is tangent to the circle: the radius vector is perpendicular to it.
    rx, ry = poses[:, 0] - cx, poses[:, 1] - cy
    dot = rx * np.cos(poses[:, 2]) + ry * np.sin(poses[:, 2])
    np.testing.assert_allclose(dot, 0.0, atol=1e-9)


@pytest.mark.parametrize("delta", [0.34, -0.2, 0.01, 1.0])
def test_heading_increment_per_step(delta: float) -> None:
    H = 25
    theta0 = 0.4
    poses = rollout(np.array([0.5, 0.5, theta0]), np.full(H, delta), V, L, DT)
    th = np.concatenate([[theta0], poses[:, 2]])
    expected = (V / L) * _sin2beta(delta) * DT
    np.testing.assert_allclose(np.diff(th), expected, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("theta0", [0.0, 0.3, math.pi / 2, -2.9])
def test_zero_steering_is_a_straight_line(theta0: float) -> None:
    H = 17
    x0, y0 = 0.1, 0.2
    poses = rollout(np.array([x0, y0, theta0]), np.zeros(H), V, L, DT)
    s = V * DT * np.arange(1, H + 1)
    np.testing.assert_allclose(poses[:, 0], x0 + s * math.cos(theta0), atol=1e-12)
    np.testing.assert_allclose(poses[:, 1], y0 + s * math.sin(theta0), atol=1e-12)
    np.testing.assert_array_equal(poses[:, 2], theta0)
    end = math.hypot(poses[-1, 0] - x0, poses[-1, 1] - y0)
    assert end == pytest.approx(V * DT * H, abs=1e-12)


_finite = st.floats(-3.0, 3.0, allow_nan=False, allow_infinity=False)


@settings(max_examples=40, deadline=None)
@given(x=_finite, y=_finite, theta=st.floats(-math.pi, math.pi), delta=st.floats(-1.0, 1.0),
       v=st.floats(0.01, 2.0), wheelbase=st.floats(0.01, 0.5), dt=st.floats(0.001, 0.5))
def test_jitted_step_matches_python(x: float, y: float, theta: float, delta: float, v: float,
                                    wheelbase: float, dt: float) -> None:
    a = step(x, y, theta, delta, v, wheelbase, dt)
    b = step.py_func(x, y, theta, delta, v, wheelbase, dt)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), H=st.integers(1, 30))
def test_jitted_rollout_matches_python(seed: int, H: int) -> None:  # noqa: N803
    rng = np.random.default_rng(seed)
    pose = np.array([rng.uniform(0, 1), rng.uniform(0, 1), rng.uniform(-math.pi, math.pi)])
    actions = rng.uniform(-0.34, 0.34, H)
    v, wheelbase, dt = rng.uniform(0.05, 1.0), rng.uniform(0.01, 0.1), rng.uniform(0.01, 0.2)
    jit = rollout(pose, actions, v, wheelbase, dt)
    py = rollout.py_func(pose, actions, v, wheelbase, dt)
    np.testing.assert_allclose(jit, py, rtol=0, atol=1e-12)
    # And a loop over the pure-Python step, written here.
    x, y, th = pose
    loop = np.empty((H, 3))
    for h in range(H):
        x, y, th = step.py_func(x, y, th, actions[h], v, wheelbase, dt)
        loop[h] = (x, y, th)
    np.testing.assert_allclose(jit, loop, rtol=0, atol=1e-12)


@pytest.mark.parametrize("delta", [0.34, -0.34, 0.05, 1.1])
@pytest.mark.parametrize("wheelbase", [0.033, 0.3])
def test_turning_radius(delta: float, wheelbase: float) -> None:
    t = math.tan(delta)
    closed = wheelbase * (4.0 + t * t) / (4.0 * abs(t))
    assert turning_radius(delta, wheelbase) == pytest.approx(closed, rel=1e-12)
    assert turning_radius(-delta, wheelbase) == turning_radius(delta, wheelbase)
    # Consistent with the rollout: arc length / heading change = radius.
    poses = rollout(np.array([0.0, 0.0, 0.0]), np.array([delta]), V, wheelbase, DT)
    assert V * DT / abs(poses[0, 2]) == pytest.approx(closed, rel=1e-12)


def test_turning_radius_straight() -> None:
    assert turning_radius(0.0, L) == math.inf


@pytest.mark.parametrize("delta", [1e-9, -1e-9, 1e-12, 1e-15, 5.55e-17])
@pytest.mark.parametrize("theta0", [0.0, 0.3, 1.0, 2.5, -2.0])
def test_tiny_steering_is_continuous_with_straight_line(delta: float, theta0: float) -> None:
    """|delta| <= 1e-9 bends the path by ~s**2 / (2 R) <= 6e-10 over s = 0.2: within 1e-9.

    Guards against the cancellation of the difference form
    ``R (sin(theta + dtheta) - sin(theta))`` with ``R ~ L / delta`` huge, which
    is off by ~1e-8 at delta = 1e-9 and does not move the car at all at 1e-17.
    """
    H = 10
    pose = np.array([0.05, 0.05, theta0])
    bent = rollout(pose, np.full(H, delta), V, L, DT)
    straight = rollout(pose, np.zeros(H), V, L, DT)
    # The true deviation, from geometry: lateral offset s^2 / (2R) <= 1e-9.
    assert (V * DT * H) ** 2 / (2 * abs(_radius(delta, L))) < 1e-9
    np.testing.assert_allclose(bent[:, :2], straight[:, :2], rtol=0, atol=1e-9)
