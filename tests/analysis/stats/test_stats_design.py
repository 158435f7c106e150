"""analysis.stats.design: the declared design, tidy observations and their units."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.stats import Design, Observations, StatsError, to_units
from analysis.stats.design import prefix_codes


def test_design_names_its_top_level_and_unit() -> None:
    d = Design(
        levels=("encoder_seed", "agent_seed", "episode"), unit="episode", paired_on="scene_seed"
    )
    assert d.top == "encoder_seed" and d.unit_levels == ("encoder_seed", "agent_seed", "episode")
    assert Design(levels=["episode", "item"], unit="episode").levels == ("episode", "item")


@pytest.mark.parametrize(
    ("kwargs", "named"),
    [
        ({"levels": (), "unit": "episode"}, "empty"),
        ({"levels": ("episode", "trial"), "unit": "episode"}, "'trial'"),
        ({"levels": ("episode", "episode"), "unit": "episode"}, "repeats"),
        ({"levels": ("item", "episode"), "unit": "item"}, "within 'episode'"),
        ({"levels": ("agent_seed", "episode"), "unit": "item"}, "'item'"),
        (
            {"levels": ("agent_seed", "episode", "item"), "unit": "episode", "paired_on": "item"},
            "finer",
        ),
    ],
)
def test_a_bad_design_is_refused_naming_the_value(kwargs: dict, named: str) -> None:
    with pytest.raises(ValueError, match=named):
        Design(**kwargs)


def test_observations_check_shapes_and_read_rows() -> None:
    with pytest.raises(StatsError, match="'episode' has shape"):
        Observations(np.zeros(3), {"episode": np.zeros(2)})
    rows = [{"seed": 1, "success": True, "episode": 0}, {"seed": 2, "success": None, "episode": 1}]
    obs = Observations.from_rows(rows, value="success", labels=["episode", "seed"])
    assert obs.metric == "success" and len(obs) == 2
    assert obs.values[0] == 1.0 and np.isnan(obs.values[1])
    with pytest.raises(StatsError, match="row 0 has no 'agent_seed'"):
        Observations.from_rows(rows, value="success", labels=["agent_seed"])


def test_items_of_one_episode_become_one_unit_and_labels_nest() -> None:
    # episode labels restart per agent seed: (agent 0, episode 0) and (agent 1, episode 0) differ
    obs = Observations(
        np.array([1.0, 3.0, 5.0, 10.0, np.nan, 20.0]),
        {
            "agent_seed": np.array([0, 0, 0, 1, 1, 1]),
            "episode": np.array([0, 0, 1, 0, 0, 0]),
            "item": np.arange(6),
        },
    )
    units = to_units(obs, Design(levels=("agent_seed", "episode", "item"), unit="episode"))
    assert sorted(units.values.tolist()) == [2.0, 5.0, 15.0]
    assert units.n_clusters == 2 and sorted(units.top_labels.tolist()) == [0, 1]
    sums, counts = units.cluster_sums()
    assert sums.tolist() == [7.0, 15.0] and counts.tolist() == [2.0, 1.0]
    with pytest.raises(StatsError, match="no 'episode' labels"):
        to_units(
            Observations(np.zeros(2), {"agent_seed": np.zeros(2)}),
            Design(levels=("agent_seed", "episode"), unit="episode"),
        )


def test_prefix_codes_follow_sorted_label_tuples() -> None:
    top = np.array(["b", "a", "b", "a"])
    sub = np.array([1, 1, 0, 1])
    assert prefix_codes([top, sub]).tolist() == [[1, 2], [0, 0], [1, 1], [0, 0]]
