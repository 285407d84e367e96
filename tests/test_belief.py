"""Belief filters (eq. bf and the switching HMM filter) and the ablation's accuracy metrics."""

import numpy as np
import pytest

from colalib.adapt.belief import (
    BayesFilter,
    SwitchingBayesFilter,
    VanillaBelief,
    episodic_accuracy,
    make_belief,
    predicted_labels,
    run_belief,
    transient_accuracy,
)


def test_vanilla_is_the_classifier():
    b = VanillaBelief()
    b.reset()
    np.testing.assert_allclose(b.update([0.3, 0.7]), [0.3, 0.7])


def test_bayes_filter_hand_computed():
    f = BayesFilter(floor=0.0)
    np.testing.assert_allclose(f.update([0.2, 0.8]), [0.2, 0.8])
    # prior [0.2, 0.8] x [0.6, 0.4] = [0.12, 0.32] -> / 0.44
    np.testing.assert_allclose(f.update([0.6, 0.4]), [0.12 / 0.44, 0.32 / 0.44])
    # x [0.9, 0.1] = [0.24545.., 0.07272..] -> normalised
    a, b = 0.12 / 0.44 * 0.9, 0.32 / 0.44 * 0.1
    np.testing.assert_allclose(f.update([0.9, 0.1]), [a / (a + b), b / (a + b)])
    f.reset()
    np.testing.assert_allclose(f.belief, [0.5, 0.5])


def test_floor_holds_and_never_underflows():
    f = BayesFilter(floor=0.01)
    for _ in range(10_000):
        b = f.update([1e-12, 1.0 - 1e-12])
    assert np.all(np.isfinite(b)) and b[0] == pytest.approx(0.01) and b.sum() == pytest.approx(1.0)
    for _ in range(10_000):
        b = f.update([0.0, 1.0])  # exact zero likelihood is fine too
    assert b[0] == pytest.approx(0.01)
    # and the belief is not locked: three contrary frames at 0.9 flip it
    for _ in range(3):
        b = f.update([0.9, 0.1])
    assert b[0] > 0.5


def test_switching_reduces_to_bayes_at_rate_zero():
    rng = np.random.default_rng(0)
    probs = rng.dirichlet([1, 1], size=200)
    np.testing.assert_allclose(
        run_belief(SwitchingBayesFilter(rate=0.0, floor=0.01), probs), run_belief(BayesFilter(floor=0.01), probs)
    )


def test_switching_prediction_step():
    f = SwitchingBayesFilter(rate=0.1, floor=0.0)
    f.belief = np.array([0.9, 0.1])
    # predict: [0.9 * 0.9 + 0.1 * 0.1, 0.1 * 0.9 + 0.9 * 0.1] = [0.82, 0.18]; then x [0.5, 0.5]
    np.testing.assert_allclose(f.update([0.5, 0.5]), [0.82, 0.18])


def test_bad_inputs():
    with pytest.raises(ValueError, match="probs"):
        BayesFilter().update([0.5, 0.5, 0.0])
    with pytest.raises(ValueError, match="probs"):
        BayesFilter().update([-0.1, 1.1])
    with pytest.raises(ValueError, match="floor"):
        BayesFilter(floor=0.6)
    with pytest.raises(ValueError, match="rate"):
        SwitchingBayesFilter(rate=0.7)
    with pytest.raises(ValueError, match="unknown belief 'kalman'"):
        make_belief("kalman")
    assert isinstance(make_belief("switching", rate=0.02), SwitchingBayesFilter)


def test_accuracy_metrics_hand_made():
    pred = np.array([[1, 0, 1], [1, 1, 0]])
    true = np.array([[1, 1, 1], [0, 1, 0]])
    np.testing.assert_allclose(transient_accuracy(pred, true), [0.5, 0.5, 1.0])
    assert episodic_accuracy(pred, true) == pytest.approx(4 / 6)
    mask = np.array([[1, 1, 1], [1, 1, 0]], bool)  # episode 2 ended before its last step
    np.testing.assert_allclose(transient_accuracy(pred, true, mask), [0.5, 0.5, 1.0])
    assert episodic_accuracy(pred, true, mask) == pytest.approx(3 / 5)
    none_alive = np.zeros_like(mask)
    assert np.isnan(transient_accuracy(pred, true, none_alive)).all()
    np.testing.assert_array_equal(predicted_labels(np.array([[0.4, 0.6], [0.5, 0.5], [0.9, 0.1]])), [1, 0, 0])
