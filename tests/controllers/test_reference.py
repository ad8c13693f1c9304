"""Tests of the Eq. 12 reference filter."""

from __future__ import annotations

import numpy as np
import pytest

from gaavoid_cosim.controllers.reference import (
    PROFILES,
    ReferenceConfig,
    ReferenceFilter,
    reference_weights,
)


@pytest.mark.parametrize("m", [1, 2, 5, 10, 15, 30, 50])
def test_weights_linear_decreasing_sum_one(m):
    w = reference_weights(m)
    assert w.shape == (m,)
    assert w.sum() == pytest.approx(1.0)
    assert w[0] == pytest.approx(2.0 / (m + 1))  # newest: 2 M / (M (M + 1))
    if m > 1:
        np.testing.assert_allclose(np.diff(w), -2.0 / (m * (m + 1)))  # linear in age
        assert w[-1] == pytest.approx(2.0 / (m * (m + 1)))


@pytest.mark.parametrize("bad", [0, -3, 2.5, 3.0, True, "5", None])
def test_period_must_be_positive_integer(bad):
    with pytest.raises(ValueError, match="period"):
        ReferenceConfig(period=bad)


def test_numpy_integer_period_accepted():
    assert ReferenceFilter(ReferenceConfig(period=np.int64(4))).weights.shape == (4,)


def test_full_window_is_eq12():
    rng = np.random.default_rng(0)
    m = 5
    f = ReferenceFilter(ReferenceConfig(period=m))
    seq = rng.uniform(-3, 3, (20, 2))
    out = np.array([f.step(k / 30, v) for k, v in enumerate(seq)])
    w = reference_weights(m)
    for k in range(m - 1, len(seq)):
        window = seq[k - m + 1 : k + 1][::-1]  # newest first
        np.testing.assert_allclose(out[k], w @ window, rtol=0, atol=1e-12)


def test_start_up_renormalises_over_available_samples():
    f = ReferenceFilter(ReferenceConfig(period=4))
    a, b, c = np.array([1.0, 0.0]), np.array([0.0, 2.0]), np.array([3.0, 3.0])
    np.testing.assert_allclose(f.step(0.0, a), a)  # first output = first planner output
    # two samples: weights (4, 3) / 7 of the M = 4 set, renormalised
    np.testing.assert_allclose(f.step(0.0, b), (4 * b + 3 * a) / 7)
    np.testing.assert_allclose(f.step(0.0, c), (4 * c + 3 * b + 2 * a) / 9)
    assert f.count == 3


def test_constant_input_passes_unchanged_and_reset_forgets():
    f = ReferenceFilter(ReferenceConfig(period=10))
    for _ in range(25):
        out = f.step(0.0, [2.0, -1.0])
    np.testing.assert_allclose(out, [2.0, -1.0])
    f.reset()
    assert f.count == 0
    np.testing.assert_allclose(f.step(0.0, [0.0, 1.0]), [0.0, 1.0])


def test_period_one_is_identity():
    f = ReferenceFilter(ReferenceConfig(period=1))
    for v in ([1.0, 2.0], [-3.0, 0.5]):
        np.testing.assert_array_equal(f.step(0.0, v), v)


def test_weights_property_is_a_copy():
    f = ReferenceFilter(ReferenceConfig(period=3))
    w = f.weights
    w[:] = 0.0
    assert f.weights.sum() == pytest.approx(1.0)


def test_rejects_bad_sample():
    f = ReferenceFilter()
    with pytest.raises(ValueError, match="v_plan"):
        f.step(0.0, [np.nan, 0.0])
    with pytest.raises(ValueError, match="v_plan"):
        f.step(0.0, [1.0, 2.0, 3.0])


def test_history_is_a_copy_of_the_window() -> None:
    filt = ReferenceFilter(ReferenceConfig(period=3))
    filt.step(0.0, np.array([1.0, 0.0]))
    filt.step(0.0, np.array([0.0, 2.0]))
    hist = filt.history
    np.testing.assert_array_equal(hist, [[0.0, 2.0], [1.0, 0.0], [0.0, 0.0]])
    hist[0] = 99.0
    assert filt.history[0, 0] == 0.0


# ----------------------------------------------------------------------------- profiles


@pytest.mark.parametrize("m", [1, 2, 5, 10, 50])
def test_profiles_sum_to_one_and_never_weigh_an_older_sample_more(m):
    for profile in PROFILES:
        w = reference_weights(m, profile)
        assert w.shape == (m,) and np.isclose(w.sum(), 1.0)
        assert np.all(np.diff(w) <= 1e-15), profile
    np.testing.assert_array_equal(reference_weights(m), reference_weights(m, "linear"))
    np.testing.assert_allclose(reference_weights(m, "uniform"), np.full(m, 1.0 / m))


def test_exponential_profile_is_the_ema_of_span_m_cut_at_m_samples():
    m = 10
    q = 1.0 - 2.0 / (m + 1)
    w = reference_weights(m, "exponential")
    np.testing.assert_allclose(w[1:] / w[:-1], q)
    np.testing.assert_allclose(w[0], (1 - q) / (1 - q**m))
    assert reference_weights(1, "exponential").tolist() == [1.0]


def test_the_filter_follows_its_profile_and_unknown_profiles_are_refused():
    f = ReferenceFilter(ReferenceConfig(period=3, profile="uniform"))
    for v in ([3.0, 0.0], [0.0, 3.0], [0.0, 0.0]):
        out = f.step(0.0, np.array(v))
    np.testing.assert_allclose(out, [1.0, 1.0])
    with pytest.raises(ValueError, match="profile must be one of linear, uniform, exponential"):
        ReferenceConfig(profile="triangular")
    with pytest.raises(ValueError, match="profile must be one of"):
        reference_weights(3, "gauss")
