"""Metrics against hand-computed closed forms and brute-force references written in the test."""
import itertools
import math

import numpy as np
import pytest

from d2d_drone.metrics import in_view, led_auc_bounds, paper_metrics, pearson, pixel_errors, r2, roc_auc, roc_curve


def brute_force_auc(labels, scores):
    """Fraction of (positive, negative) pairs ordered correctly, ties counting one half."""
    pos = [s for s, l in zip(scores, labels) if l]
    neg = [s for s, l in zip(scores, labels) if not l]
    good = sum(1.0 if p > n else 0.5 if p == n else 0.0 for p, n in itertools.product(pos, neg))
    return good / (len(pos) * len(neg))


def test_r2_closed_forms():
    # SS_res = 1, mean 2.5 -> SS_tot = 2.25 + 0.25 + 0.25 + 2.25 = 5 -> R2 = 0.8
    assert r2([1, 2, 3, 4], [1, 2, 3, 5]) == 0.8
    assert r2([1, 2, 3, 4], [2.5] * 4) == 0.0  # predicting the mean
    assert r2([1, 2, 3, 4], [1, 2, 3, 4]) == 1.0
    assert r2([1, 2, 3, 4], [4, 3, 2, 1]) == 1 - 20 / 5  # SS_res = 9 + 1 + 1 + 9
    assert math.isnan(r2([2, 2, 2], [1, 2, 3]))


def test_pearson_closed_forms():
    # dy = (-1, 0, 1), dp = (-7, -1, 8) / 3: sum dy dp = 5, sum dy^2 = 2, sum dp^2 = 114 / 9
    assert abs(pearson([1, 2, 3], [2, 4, 7]) - 15 / math.sqrt(228)) < 1e-15
    assert abs(pearson([1, 2, 3], [30, 20, 10]) + 1.0) < 1e-15
    assert abs(pearson([1, 2, 3, 4], [10, 20, 30, 40]) - 1.0) < 1e-15  # scale-invariant, unlike R2
    assert math.isnan(pearson([1, 2, 3], [5, 5, 5]))


def test_auc_hand_cases():
    # pairs (pos, neg): (.9,.8) ok, (.9,.1) ok, (.3,.8) wrong, (.3,.1) ok -> 3/4
    assert roc_auc([1, 0, 1, 0], [0.9, 0.8, 0.3, 0.1]) == 0.75
    assert roc_auc([1, 0], [0.5, 0.5]) == 0.5
    assert roc_auc([0, 0, 1, 1], [1, 2, 3, 4]) == 1.0
    assert roc_auc([1, 1, 0, 0], [1, 2, 3, 4]) == 0.0
    assert math.isnan(roc_auc([1, 1, 1], [0.1, 0.2, 0.3]))


def test_auc_matches_brute_force_with_many_ties():
    rng = np.random.default_rng(3)
    for _ in range(20):
        n = int(rng.integers(2, 40))
        labels = rng.integers(0, 2, n)
        if labels.min() == labels.max():
            labels[0] = 1 - labels[0]
        scores = rng.integers(0, 5, n).astype(float)  # few distinct values -> many ties
        assert abs(roc_auc(labels, scores) - brute_force_auc(labels.tolist(), scores.tolist())) < 1e-12


def test_roc_curve_area_is_the_auc():
    rng = np.random.default_rng(4)
    labels = rng.integers(0, 2, 50)
    scores = rng.integers(0, 7, 50).astype(float)
    fpr, tpr = roc_curve(labels, scores)
    assert (fpr[0], tpr[0]) == (0.0, 0.0) and (fpr[-1], tpr[-1]) == (1.0, 1.0)
    assert np.all(np.diff(fpr) >= 0) and np.all(np.diff(tpr) >= 0)
    area = sum((fpr[i + 1] - fpr[i]) * (tpr[i + 1] + tpr[i]) / 2 for i in range(len(fpr) - 1))
    assert abs(area - brute_force_auc(labels.tolist(), scores.tolist())) < 1e-12


def test_pixel_error_is_euclidean():
    assert pixel_errors([3, 0], [4, 0], [0, 6], [0, 8]).tolist() == [5.0, 10.0]


def test_in_view_boundaries():
    # the image's pixels span [-0.5, W - 0.5): a centre at -0.5 is on pixel 0, at 159.5 it is off
    assert in_view([-0.5, -0.51, 159.49, 159.5, 80], [0, 0, 0, 0, 170]).tolist() == [True, False, True, False, False]


def test_paper_metrics_excludes_out_of_view_frames():
    # in-view frames: u (1, 2, 3, 4) predicted (1, 2, 3, 5) -> R2 0.8; v = 80 + (4, 8, 0, 0) with
    # v predicted exact; d predicted exact; the last frame is out of view with a wild prediction.
    gt = {"u": np.array([1.0, 2, 3, 4, -20]), "v": np.array([84.0, 88, 80, 80, 80]),
          "d": np.array([1.0, 2, 3, 4, 9]), "led_status": np.array([1, 0, 1, 0, 1])}
    pred = {"u": np.array([1.0, 2, 3, 5, 500]), "v": gt["v"].copy(), "d": gt["d"] * 2,
            "led": np.array([0.9, 0.8, 0.3, 0.1, 0.0])}
    m = paper_metrics(pred, gt, cx=80.0, cy=80.0)
    assert m["n_frames"] == 5 and m["n_in_view"] == 4
    assert m["u"]["r2"] == 0.8
    assert m["v"]["r2"] == 1.0
    # d predicted as 2 d: SS_res = 1 + 4 + 9 + 16 = 30, SS_tot = 5 -> R2 = -5, Pearson = 1
    assert m["d"]["r2"] == 1 - 30 / 5 and abs(m["d"]["pearson"] - 1) < 1e-15
    # pixel errors (0, 0, 0, 1) -> median 0, mean 0.25
    assert m["px_error"]["median"] == 0.0 and m["px_error"]["mean"] == 0.25
    # dummy errors: hypot(79, 4), hypot(78, 8), 77, 76
    dummy = sorted([math.hypot(79, 4), math.hypot(78, 8), 77.0, 76.0])
    assert abs(m["px_error"]["dummy_median"] - (dummy[1] + dummy[2]) / 2) < 1e-12
    assert abs(m["px_error"]["dummy_mean"] - sum(dummy) / 4) < 1e-12
    assert m["led_auc"] == 0.75  # the hand case above; the out-of-view frame's score is ignored
    assert "led_auc_visible" not in m
    # LED side visible on frames 0, 1, 3 (and the out-of-view 4): labels (1, 0, 0), scores (.9, .8, .1)
    gt["led_visible"] = np.array([True, True, False, True, True])
    m = paper_metrics(pred, gt)
    assert m["led_auc_visible"] == 1.0
    # in-view frames 0-3: on/seen (1, T) (0, T) (1, F) (0, T): Bayes scores 1, 0, .5, 0
    assert m["led_auc_bounds"] == {"any": 1.0, "side_blind": 0.75}
    gt["led_visible"] = np.array([False, True, True, False, True])  # frames 1, 2: (0, 1), (.8, .3)
    assert paper_metrics(pred, gt)["led_auc_visible"] == 0.0


def test_paper_metrics_without_led_output():
    gt = {"u": np.array([10.0, 20]), "v": np.array([10.0, 20]), "d": np.array([1.0, 2]),
          "led_status": np.array([0, 1])}
    pred = {"u": gt["u"], "v": gt["v"], "d": gt["d"], "led": None}
    assert paper_metrics(pred, gt)["led_auc"] is None


@pytest.mark.parametrize("n_seen,n_hidden", [(2, 2), (6, 2), (1, 3), (4, 0)])
def test_led_auc_bounds_closed_forms(n_seen, n_hidden):
    # balanced states, independent of the side in view: f = n_seen / (n_seen + n_hidden)
    on = np.array([1, 0] * (n_seen + n_hidden))
    seen = np.repeat([True] * n_seen + [False] * n_hidden, 2)
    f = n_seen / (n_seen + n_hidden)
    b = led_auc_bounds(on, seen)
    assert abs(b["any"] - (1 - (1 - f) ** 2 / 2)) < 1e-12
    assert abs(b["side_blind"] - (0.5 + f / 2)) < 1e-12


def test_led_auc_bounds_hand_case():
    # on/seen: (1, T) (0, T) (1, F) (0, F) (0, F). Bayes scores 1, 0, .5, .5, .5:
    # positives 1 and .5 against negatives 0, .5, .5 -> (1 + 1 + 1) + (1 + .5 + .5) = 5 of 6 pairs
    on, seen = np.array([1, 0, 1, 0, 0]), np.array([True, True, False, False, False])
    b = led_auc_bounds(on, seen)
    assert b["any"] == 5 / 6
    # side-blind scores 1, 0, 0, 0, 0: the lit one beats all 3, the hidden lit one ties all 3
    assert b["side_blind"] == (3 + 1.5) / 6
    assert math.isnan(led_auc_bounds(np.ones(3), np.ones(3, bool))["any"])
