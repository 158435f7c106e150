"""The viewer shows the report's numbers: one episode opened both ways, identical figures."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import POUR, REPO_ROOT

from analysis.episode_eval import SEG_KEYS, evaluate_episode
from analysis.replay import open_episode
from viewer.catalog import Catalog, markdown_table
from viewer.series import HEADLINE, MERGED_HEADLINE, EpisodeSeries

POUR_PERCEPTION = REPO_ROOT / "recordings" / "pour_perception"
EPISODE = POUR_PERCEPTION / "episode_0000.mcap"


def test_viewer_series_are_the_reports_numbers() -> None:
    report = evaluate_episode(EPISODE)["segmentation"]
    with open_episode(EPISODE) as ep:
        series = EpisodeSeries.from_episode(ep)
        times = ep.step_times()
    assert series.segmentation is not None
    for key in SEG_KEYS:  # episode means, bit for bit
        assert series.segmentation[key] == report[key] or (
            np.isnan(series.segmentation[key]) and np.isnan(report[key])
        ), key
    assert series.figure() == report[HEADLINE]
    assert series.figure("fg_ari") == report["fg_ari"]
    # per frame: each of the report's frames sits on the step recorded at its time
    t_ns = (times[series.frame_steps]).astype(np.float64) / 1e9
    assert np.array_equal(t_ns, np.asarray(report["series"]["t"]))
    for key in (HEADLINE, "fg_ari", MERGED_HEADLINE):
        chart = series.per_step(key)
        expected = np.asarray(report["series"][key], np.float64)
        np.testing.assert_array_equal(chart[series.frame_steps], expected)
        others = np.ones(len(chart), bool)
        others[series.frame_steps] = False
        assert np.isnan(chart[others]).all()
    chart = series.segmentation_series()
    assert list(chart) == [HEADLINE, "fg_ari", MERGED_HEADLINE]  # the report's keys, headline first
    assert series.figure(MERGED_HEADLINE) == report[MERGED_HEADLINE] < report[HEADLINE]


def test_catalog_row_shows_the_reports_headline() -> None:
    report = evaluate_episode(EPISODE)["segmentation"]
    catalog = Catalog([POUR_PERCEPTION])
    key = catalog.entries[0].key
    assert catalog.entries[0].object_fg_ari is None  # not scored until loaded
    with open_episode(EPISODE) as ep:
        catalog.set_segmentation(key, EpisodeSeries.from_episode(ep).segmentation)
    assert catalog.get(key).object_fg_ari == report[HEADLINE]
    table = markdown_table(catalog.entries)
    assert "object FG-ARI" in table and f"{report[HEADLINE]:.3g}" in table


def test_no_segmentation_without_slot_masks() -> None:
    with open_episode(POUR / "episode_0001.mcap") as ep:
        series = EpisodeSeries.from_episode(ep)
    assert series.segmentation is None and series.figure() is None
    assert np.isnan(series.per_step(HEADLINE)).all()


@pytest.mark.parametrize("name", ["affordances", "latents"])
def test_perception_charts_use_the_replay_lookups(name: str) -> None:
    with open_episode(EPISODE) as ep:
        series = EpisodeSeries.from_episode(ep)
        step = ep.num_steps // 2
        if name == "affordances":
            pred = ep.affordances(step=step, latest=True)
            assert pred is not None
            sid = int(pred.slot_ids[0])
            np.testing.assert_array_equal(series.affordances[sid][step], pred.probabilities[0])
        else:
            lat_name = ep.latent_names()[0]
            lat = ep.latent(lat_name, step=step, latest=True)
            assert lat is not None
            np.testing.assert_array_equal(series.latents[lat_name][step], lat.mean)
