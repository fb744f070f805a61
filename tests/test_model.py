"""The swimmer model: reference values, the two code paths, derivatives, symmetry, parameters."""

import json

import casadi as ca
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import independent
from swimbench import kernels
from swimbench.model import make_swimmer

shapes = st.tuples(st.floats(-2.5, 2.5), st.floats(-2.5, 2.5)).map(np.array)
fluids = st.sampled_from(["low", "high"])


@pytest.mark.parametrize("fluid", ["low", "high"])
def test_connection_matches_the_independent_reference_values(data_dir, fluid):
    reference = json.loads((data_dir / "connection_values.json").read_text())
    swimmer = make_swimmer(fluid)
    for entry in reference[fluid]:
        np.testing.assert_allclose(swimmer.connection(entry["alpha"]), entry["A"], atol=1e-10)


@given(fluids, shapes)
def test_connection_matches_an_independent_finite_difference_model(fluid, alpha):
    swimmer = make_swimmer(fluid)
    expected = independent.connection(alpha, swimmer.link_length, swimmer.tensor)
    np.testing.assert_allclose(swimmer.connection(alpha), expected, atol=1e-7 * max(1, abs(expected).max()))


def test_independent_model_with_body_mass():
    swimmer = make_swimmer("high", link_density=0.7)
    alpha = np.array([0.4, -0.9])
    expected = independent.connection(alpha, swimmer.link_length, swimmer.tensor)
    np.testing.assert_allclose(swimmer.connection(alpha), expected, atol=1e-7)
    # body mass changes the connection (it is not just a rescaling of K)
    assert np.abs(swimmer.connection(alpha) - make_swimmer("high").connection(alpha)).max() > 1e-4


@given(fluids, st.lists(shapes, min_size=1, max_size=20))
def test_compiled_path_agrees_with_casadi_symbolic_path(fluid, alphas):
    swimmer = make_swimmer(fluid)
    conn_fn, curv_fn = swimmer.connection_function(), swimmer.curvature_function()
    batch = np.array(alphas)
    conn, curv = swimmer.connection(batch), swimmer.curvature(batch)
    for alpha, a_num, d_num in zip(batch, conn, curv):
        np.testing.assert_allclose(a_num, np.array(conn_fn(alpha)), rtol=0, atol=1e-12)
        np.testing.assert_allclose(d_num, np.array(curv_fn(alpha)).ravel(), rtol=0, atol=1e-12)


def test_interpreted_fallback_agrees_with_compiled_kernel():
    k = kernels.kernels(2)
    swimmer = make_swimmer("high")
    alpha = np.random.default_rng(0).uniform(-1, 1, (7, 2))
    fallback = kernels._Kernel(k.kernels["connection"].func, None, "connection")
    np.testing.assert_allclose(fallback(alpha, swimmer.params, n=7),
                               k.kernels["connection"](alpha, swimmer.params, n=7), atol=1e-13)


def test_batch_shapes_are_kept():
    swimmer = make_swimmer("low")
    assert swimmer.connection([0.1, 0.2]).shape == (3, 2)
    assert swimmer.connection(np.zeros((5, 2))).shape == (5, 3, 2)
    assert swimmer.connection(np.zeros((4, 5, 2))).shape == (4, 5, 3, 2)
    assert swimmer.curvature([0.1, 0.2]).shape == (3,)
    assert swimmer.curvature(np.zeros((5, 2))).shape == (5, 3)
    single = swimmer.connection([0.3, -0.4])
    np.testing.assert_array_equal(swimmer.connection(np.array([[0.3, -0.4]]))[0], single)


@given(fluids, shapes)
def test_curvature_agrees_with_finite_differences(fluid, alpha):
    swimmer = make_swimmer(fluid)
    h = 1e-5
    e1, e2 = np.array([h, 0]), np.array([0, h])
    dA2_d1 = (swimmer.connection(alpha + e1)[:, 1] - swimmer.connection(alpha - e1)[:, 1]) / (2 * h)
    dA1_d2 = (swimmer.connection(alpha + e2)[:, 0] - swimmer.connection(alpha - e2)[:, 0]) / (2 * h)
    expected = dA2_d1 - dA1_d2
    np.testing.assert_allclose(swimmer.curvature(alpha), expected,
                               atol=1e-6 * max(1, np.abs(expected).max()))


@given(fluids, shapes)
def test_mirror_symmetry_of_the_straight_swimmer(fluid, alpha):
    """Reflecting the swimmer across its body x-axis maps alpha -> -alpha, xi_y -> -xi_y and
    xi_theta -> -xi_theta: A_x is odd in alpha, A_y and A_theta are even, dA_x is even."""
    swimmer = make_swimmer(fluid)
    a, b = swimmer.connection(alpha), swimmer.connection(-alpha)
    scale = max(1.0, np.abs(a).max())
    np.testing.assert_allclose(b[0], -a[0], atol=1e-12 * scale)
    np.testing.assert_allclose(b[1:], a[1:], atol=1e-12 * scale)
    np.testing.assert_allclose(swimmer.curvature(-alpha)[0], swimmer.curvature(alpha)[0],
                               atol=1e-11 * scale)


def test_straight_swimmer_does_not_translate_along_its_axis():
    for fluid in ("low", "high"):
        assert np.allclose(make_swimmer(fluid).connection([0, 0])[0], 0, atol=1e-14)


def test_connection_is_independent_of_the_overall_drag_scale():
    a = make_swimmer("low", drag_coefficient=1.0).connection([0.3, 0.7])
    b = make_swimmer("low", drag_coefficient=7.5).connection([0.3, 0.7])
    np.testing.assert_allclose(a, b, atol=1e-13)


def test_symbolic_form_is_differentiable():
    swimmer = make_swimmer("low")
    alpha = ca.SX.sym("alpha", 2)
    jac = ca.Function("j", [alpha], [ca.jacobian(ca.vec(swimmer.connection_sx(alpha)), alpha)])
    assert np.array(jac([0.2, 0.1])).shape == (6, 2)


@pytest.mark.parametrize("kwargs, message", [
    (dict(fluid="medium"), "unknown swimmer"),
    (dict(fluid="low", link_length=0.0), "link_length"),
    (dict(fluid="low", link_length=-1), "link_length"),
    (dict(fluid="low", drag_ratio=float("nan")), "drag_ratio"),
    (dict(fluid="high", fluid_density=0), "fluid_density"),
    (dict(fluid="high", link_density=-2), "link_density"),
    (dict(fluid="high", semi_major=1, semi_minor=2), "semi_minor"),
    (dict(fluid="high", semi_major=1, semi_minor=1), "circular"),
    (dict(fluid="low", n_links=1), "n_links"),
    (dict(fluid="low", link_length="long"), "link_length"),
])
def test_bad_parameters_are_refused_with_a_message(kwargs, message):
    with pytest.raises(ValueError, match=message):
        make_swimmer(**kwargs)


def test_non_finite_shape_is_refused():
    with pytest.raises(ValueError, match="finite"):
        make_swimmer("low").connection([np.nan, 0.0])
    with pytest.raises(ValueError, match="shape"):
        make_swimmer("low").connection([0.1, 0.2, 0.3])


def test_n_link_generalisation_reduces_to_a_rigid_body_when_straight():
    """A four-link swimmer is built by the same mechanism; straight, it has no axial connection."""
    swimmer = make_swimmer("low", n_links=4)
    conn = swimmer.connection([0.0, 0.0, 0.0])
    assert conn.shape == (3, 3)
    np.testing.assert_allclose(conn[0], 0, atol=1e-14)
