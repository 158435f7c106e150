"""The viewer server without a browser: per-step posing, panels, compare, errors."""

from __future__ import annotations

import socket
import subprocess
import sys
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from conftest import POUR, REPO_ROOT, until

from analysis.replay import open_episode
from viewer.app import ViewerApp
from viewer.errors import EpisodeSelectionError, PortInUseError


@pytest.fixture()
def app(perception_run: Path) -> ViewerApp:
    with ViewerApp([perception_run, POUR], port=0) as viewer:
        yield viewer


def test_scene_follows_the_recorded_poses(app: ViewerApp) -> None:
    assert app.a is not None
    with open_episode(app.a.ep.path) as ep:
        for step in (0, 37, 80, 37):
            app.set_step(step)
            poses = ep.poses(step)
            i = ep.body_names.index("panda0_link7")
            assert np.allclose(app.a.body_position("panda0_link7"), poses.position[i])
            assert app.current_step == step
    app.set_step(10_000)  # clamped to the last step
    assert app.current_step == app.a.num_steps - 1


def test_perception_panels_and_plots_when_present(app: ViewerApp) -> None:
    assert app.a is not None and app.a.has_slots and app.a.latent_names == ["mlp_vae"]
    assert "slots" in app.controls.mode.options
    titles = app.plots.titles
    assert titles == [
        "reward",
        "object FG-ARI per frame",
        "affordances, slot 0",
        "latent mlp_vae means",
    ]
    assert app.plots.plots[1].labels == ["object_fg_ari", "fg_ari", "merged_object_fg_ari"]  # the report's keys
    assert app.series_a is not None
    headline = app.series_a.figure()
    assert headline is not None and 0.5 < headline <= 1.0  # the synthetic masks follow the ids
    assert "object FG-ARI" in app.controls.table.content
    assert f"{headline:.3g}" in app.controls.table.content
    app.set_mode("slots")
    app.set_step(20)
    assert app.a._panels["front"].image.shape[0] == 4 * 48  # the labelled overlay
    table = app.a._slot_table  # every visible slot's affordance probabilities, under its image
    assert table is not None and table.visible and table.content.startswith("| slot | area | foldable")
    app.set_mode("rgb")
    assert not table.visible
    # one panel on its own: the front camera shows segmentation while the rest follow "rgb"
    rgb_front = app.a._panels["front"].image.copy()
    app.a.set_panel_mode("front", "segmentation")
    assert app.a.panel_mode("front") == "segmentation" and app.a.panel_mode("top") == "rgb"
    step = app.current_step
    assert app.a._panels["front"].format == "png"  # a label image, lossless
    fmt, data = app.a.ep.encoded_rgb("top", step=step)  # RGB goes as the file holds it
    assert app.a._panels["top"].format == fmt and app.a._panels["top"].bytes_sent == len(data)
    assert np.array_equal(app.a._panels["top"].image, app.a.ep.frame("top", step=step).rgb)
    assert not np.array_equal(app.a._panels["front"].image, rgb_front)
    app.a.set_panel_mode("front", "as the viewer")
    assert np.array_equal(app.a._panels["front"].image, rgb_front)
    assert app.a._recon["mlp_vae"].visible


def test_slot_variants_switch_the_overlay_and_its_affordance_names(variant_run: Path) -> None:
    with ViewerApp([variant_run], port=0) as viewer:
        a = viewer.a
        assert a is not None and a.slot_variants == ["temporal"] and a.affordance_variants == ["temporal"]
        assert a._variant_pick.options == ("spatial", "temporal")
        viewer.set_mode("slots")
        viewer.set_step(20)
        table = a._slot_table
        assert table is not None and table.visible
        spatial_image, spatial_table = a._panels["front"].image.copy(), table.content
        a._variant_pick.value = "temporal"  # as the dropdown does
        assert until(lambda: a.slot_variant == "temporal")
        slots, aff = a.shown_slots(20)
        assert slots is not None and slots.masks.shape[1] > 0  # drawn with the spatial masks
        assert aff is not None and aff.probabilities[2, 1] == pytest.approx(0.9)
        assert table.content != spatial_table and "0.90" in table.content
        assert not np.array_equal(a._panels["front"].image, spatial_image)  # other names at the centroids
        a.set_slot_variant("spatial")
        assert np.array_equal(a._panels["front"].image, spatial_image) and table.content == spatial_table
        with pytest.raises(ValueError, match="no slot variant"):
            a.set_slot_variant("oace")


def test_panels_hidden_without_perception(app: ViewerApp) -> None:
    app.load("pour/episode_0001")
    assert app.a is not None and not app.a.has_slots
    assert "slots" not in app.controls.mode.options
    assert app.plots.titles == ["reward"]
    assert app.a._recon == {}


def test_compared_episodes_are_ghosts_on_one_timeline_or_beside(app: ViewerApp) -> None:
    app.compare("pour/episode_0001")
    assert app.b is not None and app.compared.layout == "ghost"
    app.set_step(50)
    assert app.b.step == 50
    assert tuple(app.b._root.position) == (0.0, 0.0, 0.0)  # drawn over A
    assert app.b.ghost == (235, 120, 20) and not app.b._frustums  # orange, no second frustums
    assert "reward pour/episode_0001 (orange)" in app.plots.plots[0].labels
    assert app.plots.titles[1] == "reward difference from A"
    assert app.controls.compare_pick.value == "pour/episode_0001"
    app.set_layout("beside")
    assert app.b is not None and app.b.ghost is None and app.b._root.position[1] > 1.0
    assert app.b.step == 50
    app.compare(None)
    assert app.b is None and app.plots.titles[1] != "reward difference from A"


def test_four_episodes_share_a_timeline_aligned_on_an_event() -> None:
    runs = [REPO_ROOT / "recordings" / "push_policy"]
    with ViewerApp(runs, port=0, episode="3") as viewer:
        keys = ["push_policy/episode_0005", "push_policy/episode_0011", "push_policy/episode_0007"]
        for slot, key in enumerate(keys):
            viewer.compare(key, slot=slot)
        assert len(viewer.views) == 4
        assert "object_at_goal" in viewer.controls.align.options
        viewer.set_step(12)
        assert [v.step for v in viewer.views] == [12, 12, 12, 12]
        firsts = [p.series.first_events["object_at_goal"] for p in [viewer._pane_a] + [
            pane for _, pane in viewer.compared.shown()]]  # fmt: skip
        viewer.set_align("object_at_goal")
        viewer.set_step(firsts[0])  # A at its first object at the goal: so is every other
        assert [v.step for v in viewer.views] == firsts
        for _, pane in viewer.compared.shown():
            aligned = viewer.compared.aligned(viewer._pane_a, pane, pane.series.reward)
            assert aligned[firsts[0]] == pane.series.reward[pane.series.first_events["object_at_goal"]]
        deltas = viewer.plots.plots[1]
        assert deltas.title == "reward difference from A" and len(deltas.labels) == 3
        with pytest.raises(EpisodeSelectionError, match="no event"):
            viewer.set_align("sphere_in_target")


def test_time_jump_and_bad_selection(perception_run: Path) -> None:
    with ViewerApp([perception_run], port=0, time_s=4.0) as viewer:
        assert viewer.current_step == 40
    with pytest.raises(EpisodeSelectionError, match="outside the episode"):
        ViewerApp([perception_run], port=0, time_s=1e6)
    with pytest.raises(EpisodeSelectionError, match="no such episode"):
        ViewerApp([perception_run], port=0, episode="episode_0042")


def test_port_in_use_is_refused(perception_run: Path) -> None:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        port = sock.getsockname()[1]
        with pytest.raises(PortInUseError, match=f"port {port}"):
            ViewerApp([perception_run], port=port)
        proc = subprocess.run(
            [
                sys.executable,
                "-m",
                "pipelines.cli",
                "view",
                str(perception_run),
                "--port",
                str(port),
            ],
            capture_output=True,
            text=True,
            timeout=120,
            cwd=REPO_ROOT,
        )
    assert proc.returncode == 1
    assert proc.stderr.strip().count("\n") == 0, proc.stderr
    assert "already in use" in proc.stderr


def test_nothing_outside_the_client_is_served(app: ViewerApp) -> None:
    assert app.host == "127.0.0.1"
    for path in (
        "/../../../../etc/passwd",
        "/%2e%2e/%2e%2e/etc/passwd",
        f"/{(POUR / 'run.json').as_posix()}",
        "/recordings/pour/run.json",
    ):
        try:
            url = f"http://127.0.0.1:{app.port}{path}?token={app.access.token}"  # past the token check
            with urllib.request.urlopen(url, timeout=10) as resp:
                body = resp.read()
        except urllib.error.HTTPError as err:
            assert err.code in (403, 404)
            continue
        assert b"root:" not in body and b'"episodes"' not in body
