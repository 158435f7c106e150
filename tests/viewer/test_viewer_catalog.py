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
    assert "**damaged**" in table and "push\\_damaged/episode\\_0000" in table  # escaped (`viewer.markup`)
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


def test_a_filter_with_a_comparison_is_sql_and_reaches_nothing_outside(damaged_run: Path, tmp_path: Path) -> None:
    cat = Catalog([POUR, damaged_run])
    rewards = {e.key: e.reward for e in cat.entries}
    best = max(r for r in rewards.values() if r is not None)
    assert [e.key for e in cat.view(filter_text=f"reward >= {best}")] == [k for k, r in rewards.items() if r == best]
    assert {e.key for e in cat.view(filter_text="status = 'damaged' and error <> ''")} == {"push_damaged/episode_0001"}
    assert [e.seed for e in cat.view(filter_text="run = 'pour' and seed > 0")] == [1]
    assert cat.filter_error == ""
    secret = tmp_path / "secret.csv"
    secret.write_text("a\n1\n")
    for bad in (f"key in (select * from read_csv('{secret}'))", "rewrd > 1", "reward > 1; drop table episodes"):
        assert cat.view(filter_text=bad) == []
        assert cat.filter_error.startswith("--where") and "\n" not in cat.filter_error
    assert len(cat.view(filter_text="pour")) == 2 and cat.filter_error == ""  # plain words again


def test_only_given_episode_files_are_allowed(damaged_run: Path) -> None:
    cat = Catalog([POUR])
    assert cat.allows(POUR / "episode_0000.mcap")
    assert not cat.allows(damaged_run / "episode_0000.mcap")
    assert not cat.allows(POUR / "run.json")
    assert not cat.allows(POUR / ".." / "push_3obj" / "episode_0000.mcap")
