"""analysis.studies.affordance_stats: Table 23's metrics clustered by test episode, checked
against scikit-learn on the items and against the statistics layer where they coincide."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy import stats
from sklearn.metrics import f1_score, precision_score, recall_score

from analysis.stats import Design, Observations, estimate_mean
from analysis.stats import intervals as iv
from analysis.studies import affordance_stats as st

SK = {"recall": recall_score, "precision": precision_score, "f1": f1_score}


def _sk(metric: str, y: np.ndarray, d: np.ndarray) -> float:
    if metric == "accuracy":
        return float((y == d).mean())
    return float(SK[metric](y, d, average="macro", zero_division=0))


def _data(seed: int, episodes: int = 6, heads: int = 2, labels: int = 5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(N,) episode of each item, (N, L) targets, (S, N, L) decisions of S heads."""
    rng = np.random.default_rng(seed)
    episode = np.repeat(np.arange(episodes), rng.integers(3, 12, size=episodes))
    y = (rng.random((episode.size, labels)) < 0.35).astype(int)
    noise = rng.random((heads, *y.shape))
    d = np.where(noise < 0.75, y[None], 1 - y[None]).astype(bool)
    return episode, y, d


def _counts(episode: np.ndarray, y: np.ndarray, d: np.ndarray) -> np.ndarray:
    g = int(episode.max()) + 1
    return np.stack([st.episode_counts(y, di, episode, g) for di in d])


@pytest.mark.parametrize("metric", st.METRICS)
def test_row_value_is_the_mean_over_heads_of_the_items_metric(metric: str) -> None:
    episode, y, d = _data(0)
    want = np.mean([_sk(metric, y, di) for di in d])
    assert st.row_value(_counts(episode, y, d), metric) == pytest.approx(want, abs=1e-12)


def test_a_label_never_true_nor_predicted_scores_zero_as_scikit_learn() -> None:
    y = np.array([[1, 0], [0, 0], [1, 0]])
    d = np.array([[[1, 0], [1, 0], [0, 0]]], bool)
    counts = _counts(np.array([0, 0, 1]), y, d)
    for metric in ("recall", "precision", "f1"):
        assert st.row_value(counts, metric) == pytest.approx(_sk(metric, y, d[0]))


def test_accuracy_se_is_the_layers_cluster_robust_se_of_items_clustered_by_episode() -> None:
    episode, y, d = _data(1, episodes=9, heads=1)
    counts = _counts(episode, y, d)
    correct = (d[0] == y.astype(bool)).mean(axis=1)  # per item: share of its decisions right
    obs = Observations(correct, {"episode": episode, "item": np.arange(episode.size)}, "accuracy")
    est = estimate_mean(obs, Design(levels=("episode", "item"), unit="item"))
    assert st.row_value(counts, "accuracy") == pytest.approx(est.estimate)
    assert st.cluster_se(st.influence(counts, "accuracy")) == pytest.approx(est.se, rel=1e-10)
    assert st.row_estimate(counts, "accuracy", n_items=len(correct)).se == pytest.approx(est.se, rel=1e-10)


@pytest.mark.parametrize("metric", st.METRICS)
def test_influence_is_the_derivative_in_each_episodes_weight(metric: str) -> None:
    episode, y, d = _data(2)
    counts = _counts(episode, y, d)
    u = st.influence(counts, metric)
    assert u.sum() == pytest.approx(0, abs=1e-12)
    h = 1e-6
    for c in range(counts.shape[1]):
        w = np.ones((1, counts.shape[1]))
        up, down = w.copy(), w.copy()
        up[0, c] += h
        down[0, c] -= h
        slope = (st.draws(counts, metric, up)[0] - st.draws(counts, metric, down)[0]) / (2 * h)
        assert slope == pytest.approx(u[c], abs=1e-6)


def test_bootstrap_draws_recompute_the_metric_on_whole_resampled_episodes() -> None:
    episode, y, d = _data(3, episodes=5)
    counts = _counts(episode, y, d)
    weights = st.resample_weights(5, n_boot=200, seed=7)
    picks = np.random.default_rng(7).integers(0, 5, size=(200, 5))
    np.testing.assert_array_equal(weights, np.stack([np.bincount(p, minlength=5) for p in picks]))
    got = st.draws(counts, "f1", weights)
    for b in (0, 1, 57, 199):
        rows = np.concatenate([np.flatnonzero(episode == e) for e in picks[b]])  # whole episodes, with repeats
        want = np.mean([f1_score(y[rows], di[rows], average="macro", zero_division=0) for di in d])
        assert got[b] == pytest.approx(want, abs=1e-12)


def test_swap_p_enumerates_every_swap_of_whole_episodes_between_the_rows() -> None:
    episode, y, d = _data(4, episodes=4, heads=2)
    other = ~d  # the second row: the opposite decisions
    first, second = _counts(episode, y, d), _counts(episode, y, other)
    observed = abs(st.row_value(first, "f1") - st.row_value(second, "f1"))
    hits = 0
    for flips in itertools.product((0, 1), repeat=4):
        swap = np.isin(episode, [e for e, f in enumerate(flips) if f])
        a = np.where(swap[None, :, None], other, d)
        b = np.where(swap[None, :, None], d, other)
        stat = abs(np.mean([f1_score(y, x, average="macro", zero_division=0) for x in a])
                   - np.mean([f1_score(y, x, average="macro", zero_division=0) for x in b]))
        hits += stat >= observed - 1e-12
    assert st.swap_p(first, second, "f1") == pytest.approx(hits / 16)
    assert st.swap_p(first, first, "f1") == 1.0


def test_swap_p_beyond_the_exact_limit_is_monte_carlo_and_seeded() -> None:
    episode, y, d = _data(5, episodes=18)
    first, second = _counts(episode, y, d), _counts(episode, y, np.roll(d, 1, axis=1))
    p = st.swap_p(first, second, "f1", n_perm=500, seed=3)
    assert p == st.swap_p(first, second, "f1", n_perm=500, seed=3)
    assert 1 / 501 <= p <= 1 and (p * 501) == pytest.approx(round(p * 501))


def test_row_difference_cluster_t_and_percentile() -> None:
    episode, y, d = _data(6, episodes=12)
    first, second = _counts(episode, y, d), _counts(episode, y, d & (np.arange(5) < 3))
    weights = st.resample_weights(12, n_boot=2000, seed=1)
    t = st.row_difference(first, second, "f1", compare="a - b", name="video/f1")
    est = st.row_value(first, "f1") - st.row_value(second, "f1")
    se = st.cluster_se(st.influence(first, "f1") - st.influence(second, "f1"))
    half = stats.t.ppf(0.975, 11) * se
    assert t.estimate == pytest.approx(est) and t.se == pytest.approx(se) and t.df == 11
    assert (t.low, t.high) == pytest.approx((est - half, est + half))
    assert t.p == pytest.approx(iv.t_p(est, se, 11.0)) and t.name == "a - b: video/f1"
    assert 0 < t.p_permutation <= 1 and t.paired and t.unit == "episode"
    boot = st.row_difference(first, second, "f1", weights, compare="a - b", name="video/f1", method="percentile")
    draws = st.draws(first, "f1", weights) - st.draws(second, "f1", weights)
    assert (boot.low, boot.high) == pytest.approx(tuple(np.quantile(draws, [0.025, 0.975])))
    assert boot.p == boot.p_permutation == t.p_permutation
    assert st.bootstrap_difference(first, second, "f1", weights) == pytest.approx((boot.low, boot.high))
    with pytest.raises(ValueError, match="method"):
        st.row_difference(first, second, "f1", compare="a - b", name="m", method="gee")


def test_row_interval_stays_inside_zero_one_and_one_episode_has_none() -> None:
    episode, y, d = _data(7, episodes=3, heads=1)
    d[:] = False
    d[0, 0, 0] = y[0, 0] == 1  # nearly nothing predicted: F1 near 0
    counts = _counts(episode, y, d)
    est = st.row_estimate(counts, "f1", n_items=len(episode))
    assert 0 <= est.low <= est.estimate <= est.high <= 1 and est.bounds == (0.0, 1.0)
    one = st.row_estimate(counts[:, :1], "f1", n_items=3)
    assert math.isnan(one.low) and one.note == "fewer than 2 clusters"
    diff = st.row_difference(counts[:, :1], counts[:, :1], "f1", compare="a - b", name="m")
    assert math.isnan(diff.p) and math.isnan(diff.low) and diff.note == "fewer than 2 clusters"
