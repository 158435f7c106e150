"""The pure metric functions: checked against scikit-learn and on decided edge cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.metrics import (
    adjusted_rand_score,
    f1_score,
    multilabel_confusion_matrix,
    precision_score,
    recall_score,
)

from analysis.metrics import (
    action_smoothness,
    adjusted_rand_index,
    bce_sum,
    first_event_time,
    hard_assignment,
    kl_per_dim,
    latent_statistics,
    mean_std,
    multilabel_scores,
    policy_summary,
    seed_table,
    segmentation_scores,
    tune_thresholds,
    wilson_interval,
)
from analysis.metrics.grouping import object_counts
from analysis.metrics.segmentation import UNASSIGNED
from analysis.plots import outcome_bars

# ----------------------------------------------------------------------------- ARI


@pytest.mark.parametrize("seed", range(12))
def test_ari_matches_sklearn_on_random_labelings(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 400))
    a = rng.integers(0, int(rng.integers(1, 6)), n)
    b = rng.integers(0, int(rng.integers(1, 6)), n)
    if seed % 3 == 0:
        b = np.where(rng.random(n) < 0.8, a, b)  # mostly agreeing
    assert adjusted_rand_index(a, b) == pytest.approx(adjusted_rand_score(a, b), abs=1e-12)


@pytest.mark.parametrize(
    ("a", "b"),
    [
        ([0, 0, 0], [1, 1, 1]),  # one cluster each
        ([0, 0, 0], [0, 1, 2]),  # one true cluster, split predicted
        ([0, 1, 2], [0, 1, 2]),  # all singletons
        ([5], [3]),  # one item
        ([0, 0, 1, 1], [1, 1, 0, 0]),  # permuted labels
    ],
)
def test_ari_degenerate_cases_follow_sklearn(a: list[int], b: list[int]) -> None:
    assert adjusted_rand_index(np.array(a), np.array(b)) == pytest.approx(adjusted_rand_score(a, b))


def test_ari_of_nothing_is_nan() -> None:
    assert math.isnan(adjusted_rand_index(np.array([]), np.array([])))


# ----------------------------------------------------------------------------- segmentation


def _onehot(labels: np.ndarray, k: int) -> np.ndarray:
    return (labels[None] == np.arange(k)[:, None, None]).astype(np.float32)


def _scene() -> np.ndarray:
    seg = np.zeros((12, 12), np.int64)
    seg[6:, :] = 1  # table
    seg[0:4, 0:4] = 2  # robot
    seg[7:9, 2:5] = 3
    seg[7:10, 7:10] = 4
    return seg


def test_perfect_masks_score_one_everywhere() -> None:
    seg = _scene()
    s = segmentation_scores(seg, _onehot(seg, 5))
    assert s["ari"] == s["fg_ari"] == s["object_fg_ari"] == pytest.approx(1.0)
    assert s["miou"] == s["robot_iou"] == pytest.approx(1.0)
    assert (s["split"], s["merged"], s["n_objects"]) == (0, 0, 2)


def test_fg_ari_counts_exactly_the_documented_ids() -> None:
    seg = _scene()
    rng = np.random.default_rng(0)
    pred = rng.integers(0, 6, seg.shape)
    s = segmentation_scores(seg, _onehot(pred, 6))
    fg = seg >= 2
    obj = seg >= 3
    assert s["ari"] == pytest.approx(adjusted_rand_score(seg.ravel(), pred.ravel()))
    assert s["fg_ari"] == pytest.approx(adjusted_rand_score(seg[fg], pred[fg]))
    assert s["object_fg_ari"] == pytest.approx(adjusted_rand_score(seg[obj], pred[obj]))


def test_background_errors_do_not_change_fg_ari() -> None:
    seg = _scene()
    pred = seg.copy()
    pred[seg <= 1] = 7  # background and table merged into one slot: fg unaffected
    s = segmentation_scores(seg, _onehot(pred, 8))
    assert s["fg_ari"] == pytest.approx(1.0) and s["ari"] < 1.0


def test_merged_and_split_objects_are_counted() -> None:
    seg = _scene()
    merged = seg.copy()
    merged[seg == 4] = 3  # both objects in slot 3
    s = segmentation_scores(seg, _onehot(merged, 5))
    assert s["merged"] == 2 and s["split"] == 0
    split = seg.copy()
    split[7:10, 9] = 0  # a third of object 4 in the background slot
    s = segmentation_scores(seg, _onehot(split, 5))
    assert s["split"] == 1


def test_hungarian_matching_is_one_to_one() -> None:
    seg = _scene()
    merged = seg.copy()
    merged[seg == 4] = 3
    s = segmentation_scores(seg, _onehot(merged, 5))
    slots = [slot for _, slot, _ in s["matches"]]
    assert len(slots) == len(set(slots)) == 1  # object 4 gets no slot (IoU 0 with the rest)
    assert 0 < s["miou"] < 1


def test_frame_without_objects_has_undefined_object_scores() -> None:
    seg = _scene()
    seg[seg >= 3] = 1
    s = segmentation_scores(seg, _onehot(seg, 3))
    assert math.isnan(s["object_fg_ari"]) and math.isnan(s["miou"])
    assert s["n_objects"] == 0 and s["fg_ari"] == pytest.approx(1.0)


def test_single_object_frame() -> None:
    seg = np.ones((6, 6), np.int64)
    seg[2:4, 2:4] = 3
    whole = segmentation_scores(seg, _onehot(seg, 4))
    assert whole["object_fg_ari"] == 1.0 and whole["miou"] == 1.0
    halves = seg.copy()
    halves[2:4, 3] = 0
    s = segmentation_scores(seg, _onehot(halves, 4))
    assert s["object_fg_ari"] == 0.0 and s["split"] == 1  # sklearn: 1 true vs 2 predicted
    stray = seg.copy()
    stray[2, 2] = 0  # one pixel of 4 astray: ARI says 0, the multi-object figure abstains
    s = segmentation_scores(seg, _onehot(stray, 4))
    assert s["object_fg_ari"] == 0.0 and s["miou"] == pytest.approx(0.75)
    assert math.isnan(s["multi_object_fg_ari"]) and math.isnan(whole["multi_object_fg_ari"])


def test_multi_object_fg_ari_is_object_fg_ari_where_two_objects_show() -> None:
    seg = _scene()
    rng = np.random.default_rng(1)
    pred = rng.integers(0, 6, seg.shape)
    s = segmentation_scores(seg, _onehot(pred, 6))
    assert s["n_objects"] == 2 and s["multi_object_fg_ari"] == s["object_fg_ari"]


def test_empty_masks_make_pixels_unassigned() -> None:
    seg = _scene()
    assert (hard_assignment(np.zeros((0, 12, 12))) == UNASSIGNED).all()
    zero = np.zeros((4, 12, 12), np.float32)
    assert (hard_assignment(zero) == UNASSIGNED).all()
    s = segmentation_scores(seg, zero)
    assert s["miou"] == 0.0 and s["n_slots_used"] == 0 and s["fg_ari"] == 0.0


def test_masks_at_lower_resolution_are_upsampled() -> None:
    seg = np.kron(_scene(), np.ones((2, 2), np.int64))  # 24 x 24
    s = segmentation_scores(seg, _onehot(_scene(), 5))
    assert s["object_fg_ari"] == pytest.approx(1.0)


# ----------------------------------------------------------------------------- affordance


def test_multilabel_scores_match_sklearn() -> None:
    rng = np.random.default_rng(1)
    y = rng.integers(0, 2, (60, 5))
    p = np.clip(y * 0.6 + rng.random((60, 5)) * 0.5, 0, 1)
    pred = p >= 0.5
    s = multilabel_scores(y, p)
    assert s["macro_f1"] == pytest.approx(f1_score(y, pred, average="macro"))
    assert s["macro_precision"] == pytest.approx(precision_score(y, pred, average="macro"))
    assert s["macro_recall"] == pytest.approx(recall_score(y, pred, average="macro"))
    np.testing.assert_allclose(s["f1"], f1_score(y, pred, average=None))
    np.testing.assert_array_equal(s["confusion"], multilabel_confusion_matrix(y, pred))
    assert s["macro_accuracy"] == pytest.approx(np.mean(pred == y))


def test_labels_nobody_has_are_undefined_not_zero() -> None:
    y = np.array([[0, 1, 0, 1, 0], [0, 1, 1, 0, 0]])
    s = multilabel_scores(y, y.astype(float))
    assert math.isnan(s["f1"][0]) and math.isnan(s["f1"][4])
    assert s["macro_f1"] == 1.0
    want = f1_score(y, y, average="macro", zero_division=np.nan)
    assert s["macro_f1"] == pytest.approx(want)


def test_zero_rows() -> None:
    s = multilabel_scores(np.zeros((0, 5)), np.zeros((0, 5)))
    assert s["n"] == 0 and math.isnan(s["macro_f1"]) and math.isnan(s["macro_accuracy"])


def test_threshold_tuning_improves_validation_f1() -> None:
    rng = np.random.default_rng(2)
    y = rng.integers(0, 2, (200, 5))
    p = np.clip(0.2 + 0.25 * y + rng.normal(0, 0.05, y.shape), 0, 1)  # positives near 0.45
    th = tune_thresholds(y, p)
    assert multilabel_scores(y, p, thresholds=th)["macro_f1"] > multilabel_scores(y, p)["macro_f1"]
    assert np.all((th > 0.2) & (th < 0.5))
    assert tune_thresholds(np.zeros((4, 5)), np.zeros((4, 5))).tolist() == [0.5] * 5


# ----------------------------------------------------------------------------- latent


def test_kl_and_bce_against_direct_formulas() -> None:
    assert kl_per_dim(np.zeros(3), np.zeros(3)).tolist() == [0.0, 0.0, 0.0]
    assert kl_per_dim(np.array([1.0]), np.array([0.0]))[0] == pytest.approx(0.5)
    t = np.array([0.0, 1.0, 1.0])
    p = np.array([0.2, 0.7, 0.9])
    want = -(np.log(0.8) + np.log(0.7) + np.log(0.9))
    assert bce_sum(t, p) == pytest.approx(want)
    assert np.isfinite(bce_sum(np.array([1.0]), np.array([0.0])))  # clipped, never inf


def test_nan_latents_are_excluded_and_counted() -> None:
    rng = np.random.default_rng(3)
    m = rng.normal(size=(10, 4))
    m[:, 3] *= 0.01  # an inactive dimension
    m[2, 0] = np.nan
    s = latent_statistics(m, np.zeros_like(m))
    assert s["n"] == 9 and s["n_nonfinite"] == 1
    assert s["active"] == [True, True, True, False] and s["active_dims"] == 3
    assert all(np.isfinite(s["kl_per_dim"]))
    none = latent_statistics(np.full((2, 3), np.nan), np.zeros((2, 3)))
    assert none["n"] == 0 and math.isnan(none["kl_mean"])


# ----------------------------------------------------------------------------- episode / policy


def test_first_event_and_smoothness() -> None:
    times = np.array([0, 100_000_000, 200_000_000])
    events = [(), ("sphere_left_cup:sphere_01",), ("sphere_in_target:sphere_01",)]
    assert first_event_time(times, events, "sphere_in_target:") == pytest.approx(0.2)
    assert first_event_time(times, events, "object_at_goal:") is None
    line = np.outer(np.arange(5), np.ones(7)) * 0.1  # constant speed: no acceleration
    s = action_smoothness(line, 0.1)
    assert s["action_speed_rms"] == pytest.approx(1.0)
    assert s["action_accel_rms"] == pytest.approx(0.0)
    assert s["action_jerk_rms"] == pytest.approx(0.0)
    assert math.isnan(action_smoothness(line[:2], 0.1)["action_accel_rms"])
    assert math.isnan(action_smoothness(line[:3], 0.1)["action_jerk_rms"])


def test_jerk_is_the_third_derivative_and_accel_the_second() -> None:
    dt = 0.1
    t = np.arange(12)[:, None] * dt
    cubic = np.repeat(t**3, 7, axis=1)  # q = t^3: second derivative 6t, third 6 everywhere
    s = action_smoothness(cubic, dt)
    assert s["action_jerk_rms"] == pytest.approx(6.0)
    second = np.diff(cubic, n=2, axis=0) / dt**2
    assert s["action_accel_rms"] == pytest.approx(float(np.sqrt(np.mean(second**2))))


def test_object_counts_count_pour_like_its_config() -> None:
    assert object_counts(["cup", "cup", *["sphere"] * 12]) == {"n_objects": 2, "n_spheres": 12}
    assert object_counts(["cube", "can", "bottle"]) == {"n_objects": 3, "n_spheres": 0}


def test_wilson_interval_known_values() -> None:
    lo, hi = wilson_interval(5, 10)
    assert (lo, hi) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == pytest.approx(1.0)
    assert all(math.isnan(x) for x in wilson_interval(0, 0))


@settings(max_examples=2000, deadline=None)
@given(n=st.integers(1, 10_000), data=st.data())
def test_wilson_bounds_hold_for_every_count(n: int, data: st.DataObject) -> None:
    k = data.draw(st.integers(0, n))
    lo, hi = wilson_interval(k, n)
    assert 0.0 <= lo <= k / n <= hi <= 1.0


def test_wilson_bounds_hold_for_every_all_success_and_all_failure_count() -> None:
    for n in range(1, 10_001):
        assert wilson_interval(n, n)[1] == 1.0 and wilson_interval(0, n)[0] == 0.0, n
    assert wilson_interval(10, 10)[1] == 1.0  # was 0.9999999999999999: a negative error bar


@settings(max_examples=12, deadline=None)
@given(n=st.sampled_from([10, 13, 25, 27]) | st.integers(1, 10_000), success=st.booleans())
def test_outcome_bars_render_all_success_and_all_failure_runs(n: int, success: bool) -> None:
    summary = policy_summary([success] * n, [100.0 if success else 0.0] * n)
    assert outcome_bars([{"path": f"runs/n{n}", "policy_summary": summary}])


def test_seed_table_is_mean_and_sample_std_across_seeds() -> None:
    seeds = [
        policy_summary([True, False], [10.0, 20.0]),
        policy_summary([True, True], [30.0, 30.0]),
    ]
    t = seed_table(seeds)
    assert t["seeds"] == 2 and t["success_mean"] == pytest.approx(0.75)
    assert t["success_std"] == pytest.approx(np.std([0.5, 1.0], ddof=1))
    assert t["reward_mean"] == pytest.approx(22.5)
    assert math.isnan(mean_std([1.0])[1])
