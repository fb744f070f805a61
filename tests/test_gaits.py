"""Fourier gaits: evaluation, JSON round trip, the BFG gait, the secant policy."""

import json
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from swimbench.gaits import FourierGait, GaitPolicy, bfg

coef = st.floats(-1, 1, allow_nan=False)


@st.composite
def gaits(draw):
    n = draw(st.integers(1, 5))
    return FourierGait(c0=[draw(coef), draw(coef)],
                       a=[[draw(coef) for _ in range(n)] for _ in range(2)],
                       b=[[draw(coef) for _ in range(n)] for _ in range(2)],
                       omega=draw(st.floats(0.1, 5)), name="g")


@given(gait=gaits())
def test_json_round_trip_is_exact(gait, tmp_path_factory):
    path = tmp_path_factory.mktemp("g") / "gait.json"
    gait.save(path)
    back = FourierGait.load(path)
    t = np.linspace(0, 10, 37)
    np.testing.assert_array_equal(back(t), gait(t))
    assert back.omega == gait.omega and back.harmonics == gait.harmonics


@given(gaits(), st.floats(0, 50))
def test_gait_is_periodic_and_matches_its_series(gait, t):
    np.testing.assert_allclose(gait(t + gait.period), gait(t), atol=1e-9)
    k = np.arange(1, gait.harmonics + 1)
    expected = gait.c0 + gait.a @ np.cos(k * gait.omega * t) + gait.b @ np.sin(k * gait.omega * t)
    np.testing.assert_allclose(gait(t), expected, atol=1e-12)


def test_bfg_is_the_papers_gait():
    t = np.linspace(0, 7, 50)
    np.testing.assert_allclose(bfg()(t), np.stack([0.6 * np.cos(t), 0.6 * np.cos(t + 1)], 1),
                               atol=1e-15)


def test_secant_policy_matches_the_action_sequence():
    policy = GaitPolicy(bfg(), 0.04)
    actions = policy.actions(100)
    obs = np.zeros((100, 4))
    obs[:, 3] = np.arange(100) * 0.04
    np.testing.assert_array_equal(policy(obs), actions)
    assert np.abs(actions).max() <= 0.6 + 1e-12


@pytest.mark.parametrize("data, message", [
    ({"type": "spline"}, "not a gait"), ([1, 2], "not a gait"),
    ({"type": "fourier", "c0": [0, 0], "a": [[1]], "b": [[1]]}, "omega"),
    ({"type": "fourier", "c0": [0, 0], "a": [[1], [1]], "b": [[1, 2], [1, 2]], "omega": 1}, "shape"),
    ({"type": "fourier", "c0": [0, 0], "a": [[1], [1]], "b": [[1], [1]], "omega": -1}, "omega"),
    ({"type": "fourier", "c0": [0, math.nan], "a": [[1], [1]], "b": [[1], [1]], "omega": 1}, "finite"),
])
def test_bad_gait_data_is_refused(data, message):
    with pytest.raises(ValueError, match=message):
        FourierGait.from_dict(data)


def test_missing_or_broken_gait_file(tmp_path):
    with pytest.raises(ValueError, match="not found"):
        FourierGait.load(tmp_path / "none.json")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        FourierGait.load(tmp_path / "bad.json")
    (tmp_path / "wrapped.json").write_text(json.dumps({"return": 1.0, "gait": bfg().to_dict()}))
    assert FourierGait.load(tmp_path / "wrapped.json").name == "bfg"
