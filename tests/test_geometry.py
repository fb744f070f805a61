"""Invariants of the reconstruction: Stokes' theorem, reversal, momentum conservation, accuracy."""

import casadi as ca
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import independent
from swimbench.dynamics import Dynamics, rollout
from swimbench.gaits import FourierGait, GaitPolicy, bfg
from swimbench.geometry import body_velocity_integral
from swimbench.mechanism import step_expr
from swimbench.protocol import ALPHA0, DT
from swimbench.model import make_swimmer

fluids = st.sampled_from(["low", "high"])


def ellipse(centre, radii, tilt):
    c, s = np.cos(tilt), np.sin(tilt)

    def loop(u):  # counter-clockwise for u in [0, 1)
        local = np.stack([radii[0] * np.cos(2 * np.pi * u), radii[1] * np.sin(2 * np.pi * u)], 1)
        return centre + local @ np.array([[c, s], [-s, c]])
    return loop


def area_integral(swimmer, centre, radii, tilt, n=48):
    """Integral of dA over the ellipse, Gauss-Legendre in r and the periodic trapezoid in angle."""
    r, w_r = np.polynomial.legendre.leggauss(n)
    r, w_r = (r + 1) / 2, w_r / 2
    phi = 2 * np.pi * np.arange(2 * n) / (2 * n)
    rr, pp = np.meshgrid(r, phi, indexing="ij")
    local = np.stack([radii[0] * rr * np.cos(pp), radii[1] * rr * np.sin(pp)], -1)
    c, s = np.cos(tilt), np.sin(tilt)
    points = centre + local @ np.array([[c, s], [-s, c]])
    jac = radii[0] * radii[1] * rr  # area element of the scaled polar map
    weights = (w_r[:, None] * jac) * (2 * np.pi / (2 * n))
    values = swimmer.curvature(points.reshape(-1, 2)).reshape(points.shape[:2] + (3,))
    return np.einsum("ij,ijk->k", weights, values)


@given(fluids, st.tuples(st.floats(-0.8, 0.8), st.floats(-0.8, 0.8)),
       st.tuples(st.floats(0.02, 0.6), st.floats(0.02, 0.6)), st.floats(0, np.pi))
def test_stokes_line_integral_of_minus_A_equals_area_integral_of_minus_dA(fluid, centre, radii, tilt):
    swimmer = make_swimmer(fluid)
    line = body_velocity_integral(swimmer, ellipse(np.array(centre), radii, tilt), samples=256)
    area = -area_integral(swimmer, np.array(centre), radii, tilt)
    scale = np.abs(area).max() + 1e-3 * radii[0] * radii[1]
    np.testing.assert_allclose(line, area, atol=1e-8 * scale + 1e-13)


def test_stokes_reverses_with_orientation():
    swimmer = make_swimmer("low")
    loop = ellipse(np.zeros(2), (0.5, 0.3), 0.7)
    forward = body_velocity_integral(swimmer, loop)
    backward = body_velocity_integral(swimmer, lambda u: loop(-u))
    np.testing.assert_allclose(backward, -forward, atol=1e-15)


def se2_inverse(g):
    x, y, theta = g
    c, s = np.cos(theta), np.sin(theta)
    return np.array([-(c * x + s * y), s * x - c * y, -theta])


@pytest.mark.parametrize("fluid", ["low", "high"])
def test_a_gait_run_backward_swims_backward(fluid):
    """Over one period, the time-reversed gait carries the swimmer by the inverse displacement."""
    swimmer = make_swimmer(fluid)
    gait = bfg()
    steps = 400
    dt = gait.period / steps
    forward = rollout(swimmer, GaitPolicy(gait, dt).actions(steps), dt=dt)["states"][-1]
    reverse = FourierGait(gait.c0, gait.a, -gait.b, gait.omega)  # alpha(-t)
    backward = rollout(swimmer, GaitPolicy(reverse, dt).actions(steps), dt=dt)["states"][-1]
    assert abs(forward[0]) > 1e-3 * swimmer.link_length
    np.testing.assert_allclose(backward[3:], ALPHA0, atol=1e-12)  # closed loop
    np.testing.assert_allclose(backward[:3], se2_inverse(forward[:3]),
                               atol=1e-9 * np.abs(forward[:3]).max())


@pytest.mark.parametrize("fluid", ["low", "high"])
def test_retracing_the_actions_returns_to_the_start(fluid):
    swimmer = make_swimmer(fluid)
    actions = GaitPolicy(bfg()).actions(300)
    there = rollout(swimmer, actions)
    dyn = Dynamics(swimmer)
    dyn.state[0] = there["states"][-1]
    for a in actions[::-1]:
        dyn.step(-a[None])
    np.testing.assert_allclose(dyn.state[0], [0, 0, 0, *ALPHA0], atol=1e-9)


@pytest.mark.parametrize("fluid", ["low", "high"])
def test_link_momentum_or_drag_sums_to_zero_along_a_trajectory(fluid):
    """At high Re the total momentum of the links (zero from rest) stays zero; at low Re the net
    drag force and torque vanish. Checked with the independent model: world link poses along the
    integrated trajectory, velocities by finite differences in time."""
    swimmer = make_swimmer(fluid)
    dt = 1e-3
    rng = np.random.default_rng(3)
    actions = np.repeat(rng.uniform(-1.2, 1.2, (20, 2)), 50, axis=0)  # piecewise constant
    states = rollout(swimmer, actions, dt=dt)["states"]
    l, tensor = swimmer.link_length, np.array(swimmer.tensor)
    worst, checked = 0.0, 0
    for k in range(10, len(actions) - 1, 97):
        if not np.allclose(actions[k - 1], actions[k]):
            continue
        poses = independent.link_poses(states[k, :3], states[k, 3:], l)
        rates = (independent.link_poses(states[k + 1, :3], states[k + 1, 3:], l)
                 - independent.link_poses(states[k - 1, :3], states[k - 1, 3:], l)) / (2 * dt)
        total, size = np.zeros(3), 0.0
        for pose, rate in zip(poses, rates):
            c, s = np.cos(pose[2]), np.sin(pose[2])
            u = np.array([c * rate[0] + s * rate[1], -s * rate[0] + c * rate[1], rate[2]])
            p = tensor * u
            f = np.array([c * p[0] - s * p[1], s * p[0] + c * p[1]])
            total += [f[0], f[1], p[2] + pose[0] * f[1] - pose[1] * f[0]]
            size += np.abs(p).sum()
        worst = max(worst, np.abs(total).max() / size)
        checked += 1
    assert checked >= 8
    assert worst < 1e-5


@pytest.mark.parametrize("fluid", ["low", "high"])
def test_rk4_step_is_far_more_accurate_than_any_score_can_see(fluid):
    """The environment's step against a 32-sub-step reference over the BFG episode: the error must
    stay far (100x) below the 1e-6 relative precision at which scores are compared."""
    swimmer = make_swimmer(fluid)
    actions = GaitPolicy(bfg()).actions(1000)
    env_final = rollout(swimmer, actions)["states"][-1]
    state, action = ca.SX.sym("s", 5), ca.SX.sym("a", 2)
    fine = ca.Function("fine", [state, action], [step_expr(swimmer.connection_sx, state, action, DT, 32)])
    s = np.array([0, 0, 0, *ALPHA0])
    for a in actions:
        s = np.array(fine(s, a)).ravel()
    assert np.abs(env_final - s).max() < 1e-8 * np.abs(s[:2]).max()
