"""The episode browser's list: facts, damage, filter, sort, selection, served paths."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import POUR

from viewer.catalog import Catalog, markdown_table
from viewer.errors import EpisodeSelectionError


def test_damaged_episode_is_listed_as_damaged(damaged_run: Path) -> None:
    cat = Catalog([damaged_run])
    status = {e.key: e.status for e in cat.entries}
    assert status == {
        "push_damaged/episode_0000": "complete",
        "push_damaged/episode_0001": "damaged",
    }
    bad = cat.get("push_damaged/episode_0001")
    assert bad.error and "\n" not in bad.error
    table = markdown_table(cat.entries)
    assert "**damaged**" in table and "push_damaged/episode_0000" in table
    assert cat.select(None).key == "push_damaged/episode_0000"
    with pytest.raises(EpisodeSelectionError, match="damaged"):
        cat.select("episode_0001")


def test_filter_sort_and_select(damaged_run: Path) -> None:
    cat = Catalog([POUR, damaged_run])
    assert [e.key for e in cat.view(filter_text="pour")] == [
        "pour/episode_0000",
        "pour/episode_0001",
    ]
    assert [e.seed for e in cat.view(filter_text="pour", sort_key="seed", descending=True)] == [
        1,
        0,
    ]
    assert {e.status for e in cat.view(filter_text="push")} == {"complete", "damaged"}
    assert cat.select("1").key == "pour/episode_0001"
    assert cat.select("pour/episode_0000").seed == 0
    with pytest.raises(EpisodeSelectionError, match="no such episode"):
        cat.select("nope")


def test_only_given_episode_files_are_allowed(damaged_run: Path) -> None:
    cat = Catalog([POUR])
    assert cat.allows(POUR / "episode_0000.mcap")
    assert not cat.allows(damaged_run / "episode_0000.mcap")
    assert not cat.allows(POUR / "run.json")
    assert not cat.allows(POUR / ".." / "push_3obj" / "episode_0000.mcap")
