"""analysis.studies.vae_objects_stats: study B's validation losses per frame, clustered by
episode, recomputed by hand (numpy, scipy) from a synthetic evaluate-stage file."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from analysis.studies import vae_objects_stats as vs


def _losses(n: int, seed: int, episodes: int = 4, frames: int = 5) -> dict:
    """An evaluate-stage file of one count: `episodes` x `frames` validation frames, two models."""
    rng = np.random.default_rng(seed)
    names = [f"episode_{e:04d}.mcap" for e in range(episodes) for _ in range(frames)]
    steps = [k for _ in range(episodes) for k in range(frames)]
    pixels = rng.integers(0, 30 * n, size=len(names)).tolist()
    pixels[0] = 0  # a frame with every object hidden
    models = {f"{kind}_vae_{n}obj": {"kind": kind, "checkpoint": f"models/{kind}_vae_{n}obj.pt",
                                     "bce": (rng.random(len(names)) * 10 * n).tolist(),
                                     "kl": (rng.random(len(names)) * n).tolist()} for kind in ("mlp", "conv")}
    return {"frames": [[f, s] for f, s in zip(names, steps, strict=True)], "object_pixels": pixels, "models": models}


def _t(values: np.ndarray) -> tuple[float, float, float]:
    """Mean of cluster values with the t interval (equal cluster sizes: the CR1 interval)."""
    m, se = values.mean(), values.std(ddof=1) / math.sqrt(values.size)
    half = stats.t.ppf(0.975, values.size - 1) * se
    return m, m - half, m + half


def test_raw_loss_is_the_pooled_frame_mean_clustered_by_episode() -> None:
    doc = _losses(2, 0)
    est = vs.estimates(doc, "mlp_vae_2obj")["val_loss"]
    loss = np.add(doc["models"]["mlp_vae_2obj"]["bce"], doc["models"]["mlp_vae_2obj"]["kl"])
    per_episode = loss.reshape(4, 5).mean(axis=1)  # equal frames per episode
    assert (est["estimate"], est["low"], est["high"]) == pytest.approx(_t(per_episode))
    assert est["estimate"] == pytest.approx(loss.mean())
    assert (est["n_clusters"], est["n_units"], est["level"], est["unit"]) == (4, 20, "episode", "item")


def test_loss_per_object_pixel_is_each_episodes_total_over_its_pixels() -> None:
    doc = _losses(3, 1)
    m = doc["models"]["conv_vae_3obj"]
    loss = (np.add(m["bce"], m["kl"])).reshape(4, 5)
    pixels = np.array(doc["object_pixels"], float).reshape(4, 5)
    want = _t(loss.sum(axis=1) / pixels.sum(axis=1))
    got = vs.estimates(doc, "conv_vae_3obj")["val_loss_per_object_pixel"]
    assert (got["estimate"], got["low"], got["high"]) == pytest.approx(want)
    assert got["unit"] == "episode"


def test_an_episode_without_visible_objects_is_left_out() -> None:
    doc = _losses(1, 2, episodes=3)
    doc["object_pixels"] = [0] * 5 + doc["object_pixels"][5:]
    obs = vs.observations(doc, "mlp_vae_1obj", "val_loss_per_object_pixel")
    assert math.isnan(obs.values[0]) and np.isfinite(obs.values[1:]).all()
    assert vs.estimates(doc, "mlp_vae_1obj")["val_loss_per_object_pixel"]["n_clusters"] == 2


def test_counts_compare_unpaired_in_one_family_of_every_pair_kind_and_metric() -> None:
    by_count = {n: _losses(n, 10 + n) for n in (1, 2, 3)}
    family, meta = vs.family(by_count, ["mlp", "conv"], "holm")
    assert family.size == 3 * 2 * 2 and family.correction == "holm"
    assert [t.name for t in family.tests[:3]] == ["2obj - 1obj: mlp/val_loss_per_object_pixel",
                                                  "3obj - 1obj: mlp/val_loss_per_object_pixel",
                                                  "3obj - 2obj: mlp/val_loss_per_object_pixel"]
    assert meta[1] == {"a": "1obj", "b": "3obj", "figure": "mlp/val_loss_per_object_pixel", "kind": "mlp",
                       "registered_metric": True}
    test = family.tests[1]
    ratio = {n: vs.observations(by_count[n], f"mlp_vae_{n}obj", "val_loss_per_object_pixel").values for n in (1, 3)}
    v3, v1 = ratio[3].var(ddof=1) / 4, ratio[1].var(ddof=1) / 4
    df = (v3 + v1) ** 2 / (v3**2 / 3 + v1**2 / 3)  # Welch-Satterthwaite over episodes
    assert not test.paired and test.estimate == pytest.approx(ratio[3].mean() - ratio[1].mean())
    assert test.se == pytest.approx(math.sqrt(v3 + v1)) and test.df == pytest.approx(df)
    assert test.p_t == pytest.approx(2 * stats.t.sf(abs(test.estimate) / test.se, df))
    assert test.p == max(test.p_t, test.p_permutation)  # 8 one-frame clusters: the permutation must agree


def test_hypothesis_tests_parse_counts_and_kinds() -> None:
    by_count = {n: _losses(n, 20 + n) for n in (1, 3)}
    make = vs.hypothesis_tests(by_count)
    test = make("3obj - 1obj", "mlp/val_loss_per_object_pixel")
    assert test is not None and test.compare == "3obj - 1obj"
    assert test.metric == "mlp/val_loss_per_object_pixel"
    assert make("2obj - 1obj", "mlp/val_loss") is None  # no 2-object run
    assert make("3obj - 1obj", "vit/val_loss") is None and make("3obj - 1obj", "mlp/bce") is None
    assert make("three - one", "mlp/val_loss") is None
