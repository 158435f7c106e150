"""`rolldeck experiment bc-pour --quick` end to end: real demos, training, recorded rollouts,
and a report whose every cell is recomputed here from the recordings it links to."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import time
import urllib.parse
from html import unescape as html_unescape
from pathlib import Path

import numpy as np
import pytest
import torch

from analysis.links import parse_episode_path
from analysis.metrics.stats import mean_std
from analysis.replay import open_episode, open_run
from analysis.stats import Design, Family, estimate_mean, paired_difference
from analysis.studies.bc_pour_merge import merge_figures, row_merges
from analysis.studies.manifest import read_experiment
from pipelines.bc_controller import BCController
from pipelines.encoders import PerceptionOutput
from pipelines.experiments.bc_pour import QUICK, BCPourConfig
from pipelines.representations import Encoded, get_spec, vector
from tests.pipelines.experiments.study_checks import rollout_observations, same

DESIGN = Design(levels=("agent_seed", "scene_seed"), unit="scene_seed", paired_on="scene_seed")
"""The design as this test reads it: rollouts (scenes) within agent seeds, paired on the scene."""
BOUNDS = {"success": (0.0, 1.0), "reward": (0.0, 100.0)}


def _rolldeck(*args: str, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "pipelines.cli", *args], capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope="module")
def experiment(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("bc") / "exp"
    proc = _rolldeck("experiment", "bc-pour", "--quick", "--out", str(out), "--workers", "2")
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out


def test_quick_table_is_computed_from_the_recordings(experiment: Path) -> None:
    cfg = BCPourConfig(**QUICK)
    results = json.loads((experiment / "results.json").read_text())
    names = [e["name"] for e in results["encoders"]]
    assert names == list(cfg.rows) == [*cfg.all_encoders, "slots+ensemble"]
    raw: dict[str, list[tuple[int, int, bool, float]]] = {}
    for entry in results["encoders"]:
        rates, rewards = [], []
        assert len(entry["seeds"]) == cfg.agents
        for seed in entry["seeds"]:
            run = open_run(experiment / seed["run"])
            assert len(run.episode_paths) == cfg.eval_episodes and not run.incomplete_paths
            outcomes = []
            for path in run.episode_paths:
                with open_episode(path) as ep:
                    encoder, kind = cfg.rows[entry["name"]]
                    suffix = f"@{cfg.ensemble_replan}" if kind == "bc-ensemble" else ""
                    assert ep.info.policy == f"{kind}:{encoder}/seed{seed['seed']}{suffix}"
                    outcomes.append((ep.summary.success, ep.summary.reward, ep.info.seed))
                    # the true segmentation is kept by agent seed 0's runs only (the merged-mask figures')
                    segmented = ep.segmentation(cfg.camera, step=0) is not None
                    assert segmented == (seed["seed"] == 0), (entry["name"], seed["seed"])
            assert sorted(o[2] for o in outcomes) == [cfg.eval_seed + i for i in range(cfg.eval_episodes)]
            raw.setdefault(entry["name"], []).extend((seed["seed"], o[2], bool(o[0]), float(o[1])) for o in outcomes)
            rates.append(np.mean([o[0] for o in outcomes]))
            rewards.append(np.mean([o[1] for o in outcomes]))
            assert seed["summary"]["success_rate"] == pytest.approx(rates[-1])
            manifest = json.loads((experiment / seed["run"] / "run.json").read_text())
            assert manifest["config"]["rep_dim"] == entry["size"]
            assert (experiment / seed["agent"]).is_file()
        table = entry["table"]
        assert (table["success_mean"], table["reward_mean"]) == pytest.approx((mean_std(rates)[0], mean_std(rewards)[0]))
        assert table["success_std"] == pytest.approx(mean_std(rates)[1])
        for metric, bounds in BOUNDS.items():  # clustered at the agent seed, inside the metric's range
            est = estimate_mean(rollout_observations(raw[entry["name"]], metric), DESIGN, bounds=bounds)
            assert est.n_clusters == cfg.agents and est.estimate == pytest.approx(table[f"{metric}_mean"])
            for stored, computed in zip(table[f"{metric}_interval"], (est.low, est.high), strict=True):
                same(stored, computed)
            assert "success_ci95" not in table and "reward_ci95" not in table  # the pooled Wilson and t are gone
    sizes = {e["name"]: e["size"] for e in results["encoders"]}
    assert sizes["slots"] == 912 and sizes["slots_what"] == 512 and sizes["slots6"] == 6 * 228
    assert sizes["proprio"] == 0 and sizes["conv_vae"] == 32 and sizes["slots+ensemble"] == 912
    # every row against slots on the same (agent seed, scene seed) pairs
    by = {e["name"]: e for e in results["encoders"]}
    comparisons = results["comparisons"]
    assert {c["b"] for c in comparisons} == set(names) - {"slots"} and {c["a"] for c in comparisons} == {"slots"}
    # the fine-tuning comparison: the SOLV rows QUICK runs, paired the same way
    assert {(c["a"], c["b"]) for c in results["fine_tuning"]} == {("solv_pretrained", "solv_finetuned")}
    # the merge comparison: the same slots, merged by cosine or by the occupied merge
    assert {(c["a"], c["b"]) for c in results["merge_pairs"]} == {("slots", "slots_occupied")}
    assert by["slots_occupied"]["merge"] == "occupied" and by["slots"]["merge"] == "vector"
    for key, rows in (("main", comparisons), ("fine_tuning", results["fine_tuning"]),
                      ("merge", results["merge_pairs"])):
        # every difference recomputed from the recordings: paired on (agent seed, scene seed),
        # clustered at the agent seed; Holm over the whole table's family
        tests = []
        for c in rows:
            d = paired_difference(rollout_observations(raw[c["b"]], c["figure"]), rollout_observations(raw[c["a"]], c["figure"]), DESIGN,
                                  compare=f"{c['b']} - {c['a']}")
            assert (c["n_units"], c["n_clusters"]) == (cfg.agents * cfg.eval_episodes, cfg.agents)
            assert c["mean_second"] == pytest.approx(by[c["a"]]["table"][f"{c['figure']}_mean"])
            assert c["mean_first"] == pytest.approx(by[c["b"]]["table"][f"{c['figure']}_mean"])
            assert c["estimate"] == pytest.approx(d.estimate)
            for k in ("low", "high", "p", "p_permutation"):
                same(c[k], getattr(d, k))
            tests.append(d)
        family = results["families"][key]
        assert family["size"] == len(rows) and family["correction"] == cfg.correction == "holm"
        adjusted = Family(family["name"], tuple(tests), "holm").adjust()
        for c, t in zip(rows, adjusted.tests, strict=True):
            same(c["p_adjusted"], t.p_adjusted)
            assert c["resolved"] == t.resolved and c["family"] == family["name"]
    assert results["families"]["main"]["size"] == 2 * (len(names) - 1)  # every row x success + reward
    # the pre-registered hypotheses: the preset's claims, tested on the recordings
    hyp = results["hypotheses"]
    assert [h["compare"] for h in hyp["hypotheses"]] == [h["compare"] for h in cfg.hypotheses] == [
        "solv_finetuned - solv_pretrained", "slots - slots_what"]
    registration = read_experiment(experiment).registration
    for h in hyp["hypotheses"]:
        a, b = (p.strip() for p in h["compare"].split(" - "))
        d = paired_difference(rollout_observations(raw[a], h["metric"]), rollout_observations(raw[b], h["metric"]), DESIGN, compare=h["compare"])
        assert h["test"]["estimate"] == pytest.approx(d.estimate) and h["test"]["n_clusters"] == cfg.agents
        verdict = h["verdict"]["verdict"]
        if registration.evaluated_at is None:  # a folder whose registration was not recorded
            assert verdict == "exploratory"
        else:
            assert h["fixed_at"] <= registration.evaluated_at == hyp["evaluated_at"]
            assert verdict in ("confirmed", "refuted", "indeterminate")
    assert sizes["solv_finetuned"] == 912
    # merged-mask figures of every main row that records slot sets, from its seed-0 evaluation run
    row_merge = results["row_merge"]
    assert set(row_merge) == {"slots", "slots_what", "solv_pretrained", "solv_finetuned"}
    for name, doc in row_merge.items():
        assert doc["run"] == by[name]["seeds"][0]["run"] and doc["frames"] > 0  # named from the folder
        assert [m["merge_to"] for m in doc["merged"]] == [4]
        assert -1 <= doc["unmerged"]["object_fg_ari"] <= 1 and 0 <= doc["merged"][0]["merge_changes"] <= 1
    # a row whose policy merges otherwise is scored with its own merge
    occupied = dict(by["slots"], merge="occupied", name="slots_occupied_view")
    doc = row_merges(experiment, [occupied])["slots_occupied_view"]
    assert [(m["merge_to"], m["merge"]) for m in doc["merged"]] == [(4, "occupied")]
    assert doc == merge_figures(experiment / by["slots"]["seeds"][0]["run"], counts=(), variants=((4, "occupied"),),
                                root=experiment)
    assert doc["run"] == by["slots"]["seeds"][0]["run"]  # named from the experiment folder
    assert doc["unmerged"] == row_merge["slots"]["unmerged"]


def test_report_cells_link_to_runs_that_exist(experiment: Path) -> None:
    html = (experiment / "report.html").read_text()
    assert html.count("<img") >= 3
    text = html_unescape(html)
    cfg = BCPourConfig(**QUICK)
    design = (f"unit: rollout (one scene of one agent); random levels: agent seed ({cfg.agents}, top), scene "
              f"({cfg.eval_episodes} per agent); one encoder seed per row: the ± is over agents; the encoder's own "
              "seed-to-seed spread is not measured")
    assert text.count(design) >= 4  # the main table and each comparison table
    results = json.loads((experiment / "results.json").read_text())
    for family in results["families"].values():
        assert f"Family: <b>{family['name']}</b>: {family['size']} tests, holm" in text
    assert "Pre-registered hypotheses" in text and "solv_finetuned - solv_pretrained" in text
    anchors = set(re.findall(r'href="#(runs-[\w+]+)"', html))
    assert anchors == {f"runs-{n}" for n in BCPourConfig(**QUICK).rows}
    for anchor in anchors:
        assert f"id='{anchor}'" in html
    folders = re.findall(r"<a href='(eval/[\w/+]+)/'>", html)
    assert folders and all((experiment / f / "run.json").is_file() for f in folders)
    for run, index in re.findall(r"rolldeck view (\S+) --episode (\d+)", html):
        assert any(f"episode_{int(index):04d}" in p.name for p in open_run(run).episode_paths)
    links = re.findall(r"href='(http://127\.0\.0\.1:8080/\?websocket=[^']+)'", html)
    cfg = BCPourConfig(**QUICK)
    assert len(links) == len(cfg.rows) * cfg.agents * cfg.eval_episodes  # every episode, into the viewer
    for link in links:
        ws = urllib.parse.parse_qs(urllib.parse.urlparse(html_unescape(link)).query)["websocket"][0]
        run, index, step = parse_episode_path(urllib.parse.urlparse(ws).path)
        assert any(p.name == f"episode_{index:04d}.mcap" for p in open_run(run).episode_paths) and step == 0


@pytest.mark.parametrize("row", ["slots", "solv_finetuned"])
def test_recorded_slots_reproduce_the_policy_chunk(experiment: Path, row: str) -> None:
    """The slot set recorded at a query step, through the representation and the saved
    policy, gives exactly the chunk the episode recorded: the table traces to the file (a
    SOLV row's set is its binder's, of the frame's RGB and depth, both recorded)."""
    agent = experiment / "agents" / row / "seed0.pt"
    controller = BCController(agent)
    path = open_run(experiment / "eval" / row / "seed0").episode_paths[0]
    with open_episode(path) as ep:
        steps = list(ep.steps())
        slot_times = [t for t, _ in ep.iter_slots()]
        assert len(slot_times) == -(-(len(steps) - 1) // 10)  # one encoding per chunk
        slots = ep.slots(step=0)
        rep = vector(get_spec(row), Encoded(PerceptionOutput(slots, None, None), None))
        with torch.no_grad():
            chunk = controller.model(torch.from_numpy(rep)[None], torch.from_numpy(steps[0].joint_pos[:7].astype(np.float32))[None])[0]
        np.testing.assert_allclose(steps[1].action_chunk, chunk.numpy(), atol=1e-5)
        if row == "slots":
            assert ep.affordances(step=0) is not None
        else:
            assert slots.source.model == "solv_finetuned" and ep.frame("close", step=0).depth is not None


def test_ensembled_actions_are_the_weighted_chunks_of_the_recorded_slots(experiment: Path) -> None:
    """bc-ensemble: a query every 2 steps, each step's target the exp(-0.01 i) weighted mean
    of the chunks that cover it, each chunk recomputed from the slot set the episode recorded."""
    from pipelines.bc_controller import ENSEMBLE_DECAY

    controller = BCController(experiment / "agents" / "slots" / "seed0.pt")
    path = open_run(experiment / "eval" / "slots+ensemble" / "seed0").episode_paths[0]
    with open_episode(path) as ep:
        steps = list(ep.steps())
        assert len(list(ep.iter_slots())) == -(-(len(steps) - 1) // 2)
        chunks = []
        for t in (0, 2, 4):
            rep = vector(get_spec("slots"), Encoded(PerceptionOutput(ep.slots(step=t), None, None), None))
            joints = torch.from_numpy(steps[t].joint_pos[:7].astype(np.float32))[None]
            with torch.no_grad():
                chunks.append((t, controller.model(torch.from_numpy(rep)[None], joints)[0].numpy()))
    for t in range(6):
        cover = [c[t - s] for s, c in chunks if s <= t]
        w = np.exp(-ENSEMBLE_DECAY * np.arange(len(cover)))
        np.testing.assert_allclose(steps[t + 1].action_chunk[0], (w[:, None] * cover).sum(0) / w.sum(), atol=1e-5)


def test_rerun_resumes_without_redoing_anything(experiment: Path) -> None:
    files = sorted(experiment.rglob("*.mcap")) + sorted(experiment.rglob("*.pt"))
    before = {p: p.stat().st_mtime_ns for p in files}
    proc = _rolldeck("experiment", "bc-pour", "--quick", "--out", str(experiment), "--workers", "1")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert {p: p.stat().st_mtime_ns for p in files} == before
    assert read_experiment(experiment).stages["evaluate"].runs == 2


def test_record_runs_a_trained_policy(experiment: Path, tmp_path: Path) -> None:
    agent = experiment / "agents" / "proprio" / "seed0.pt"
    out = tmp_path / "run"
    proc = _rolldeck("record", "--task", "pour", "--policy", f"bc:{agent}", "--episodes", "1", "--camera", "close",
                     "--resolution", "64", "--mesh", "collision", "--seconds", "2", "--out", str(out))
    assert proc.returncode == 0, proc.stderr[-2000:]
    with open_episode(open_run(out).episode_paths[0]) as ep:
        assert ep.info.policy == "bc:proprio/seed0" and ep.num_steps == 21


@pytest.mark.parametrize("args, message", [
    (["--config", "missing.json"], "unreadable config"),
    (["--quick", "--config", "{bad}"], "unreadable config"),
])
def test_bad_config_is_one_line(tmp_path: Path, args: list[str], message: str) -> None:
    if args[-1] == "{bad}":
        (tmp_path / "bad.json").write_text('{"demoz": 3}')
        args = [*args[:-1], str(tmp_path / "bad.json")]
        message = "unknown config key(s) demoz"
    else:
        args = [args[0], str(tmp_path / args[1])]
    proc = _rolldeck("experiment", "bc-pour", "--out", str(tmp_path / "exp"), *args)
    assert proc.returncode != 0
    assert message in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "exp").exists()


def test_another_config_in_the_same_folder_is_refused(experiment: Path) -> None:
    proc = _rolldeck("experiment", "bc-pour", "--out", str(experiment))
    assert proc.returncode == 1
    assert "another config" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_rollouts_run_on_ray(tmp_path: Path) -> None:
    pytest.importorskip("ray", reason="ray (the [ray] extra) is not installed")
    config = tmp_path / "tiny.json"
    config.write_text(json.dumps({"demos": 2, "agents": 1, "encoders": ["proprio"], "ablations": [],
                                  "eval_episodes": 2, "epochs": 2, "episode_seconds": 2.0}))
    out = tmp_path / "exp"
    proc = _rolldeck("experiment", "bc-pour", "--config", str(config), "--out", str(out), "--ray", "local")
    assert proc.returncode == 0, proc.stderr[-2000:]
    for run in (out / "demos", out / "eval" / "proprio" / "seed0"):
        assert len(open_run(run).episode_paths) == 2
    assert json.loads((out / "results.json").read_text())["encoders"][0]["table"]["episodes"] == 2


def test_report_cell_click_reaches_the_episode_in_the_viewer(experiment: Path) -> None:
    """From the report opened from disk: a table cell leads to its runs, an episode link
    there opens that episode in a running viewer."""
    from analysis.studies.bc_pour import write_report
    from viewer import browser
    from viewer.app import ViewerApp

    if not browser.available():
        pytest.skip("needs playwright + chromium")
    with ViewerApp([experiment / "eval"], port=0) as app:
        write_report(experiment, viewer=f"127.0.0.1:{app.port}")
        with browser.chromium_page() as page:
            page.goto(app.url)  # the printed URL, opened once: its token cookie lets report links in
            page.goto((experiment / "report.html").as_uri())
            page.locator("table").first.locator("a").nth(13).click()  # row 2 (slots_what), success column
            assert page.evaluate("location.hash") == "#runs-slots_what"
            page.locator("#runs-slots_what + table a.ok, #runs-slots_what + table a.ko").nth(2).click()
            page.get_by_text("Timeline").first.wait_for(timeout=60_000)
            deadline = time.monotonic() + 60
            while app.a_key != "slots_what/seed0/episode_0002" and time.monotonic() < deadline:
                time.sleep(0.2)
            assert app.a_key == "slots_what/seed0/episode_0002"


def test_pour_hard_with_a_held_out_split(tmp_path: Path) -> None:
    """bc-pour on pour-hard: demos and the main table on the train split, every agent again on
    a held-out split (its own table, runs and paired comparisons), the scenes as that split draws them."""
    config = tmp_path / "hard.json"
    config.write_text(json.dumps({"task": "pour-hard", "splits": ["ood-kind"], "demos": 2, "agents": 1,
                                  "encoders": ["slots", "proprio"], "ablations": [], "ensemble": [],
                                  "eval_episodes": 2, "epochs": 2, "episode_seconds": 3.0}))
    out = tmp_path / "exp"
    proc = _rolldeck("experiment", "bc-pour", "--config", str(config), "--out", str(out), "--workers", "2")
    assert proc.returncode == 0, proc.stderr[-2000:]
    results = json.loads((out / "results.json").read_text())
    held = results["splits"]["ood-kind"]
    assert [e["name"] for e in held["encoders"]] == ["slots", "proprio"]
    assert [(c["a"], c["b"]) for c in held["comparisons"]] == [("slots", "proprio")] * 2
    # one family: both splits' comparisons, success and reward, against slots
    assert results["families"]["main"]["size"] == 4 and "train + ood-kind splits" in results["families"]["main"]["name"]
    assert results["hypotheses"]["hypotheses"] == []  # no claim's two rows ran
    for split, entry in (("train", results["encoders"][0]), ("ood-kind", held["encoders"][0])):
        run = out / entry["seeds"][0]["run"]
        assert run.parent.parent.name == ("eval" if split == "train" else "eval-ood-kind")
        for path in open_run(run).episode_paths:
            with open_episode(path) as ep:
                facts = ep.info.config["task_facts"]
                assert facts["split"] == split
                assert split == "train" or "bowl" in facts["distractor_kinds"]
    html = (out / "report.html").read_text()
    assert "Held-out split: ood-kind" in html and "id='ood-kind-runs-slots'" in html
    config.write_text(json.dumps({"splits": ["ood"]}))
    proc = _rolldeck("experiment", "bc-pour", "--config", str(config), "--out", str(tmp_path / "x"))
    assert proc.returncode == 2 and "pour-hard only" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_a_config_that_only_adds_rows_resumes_with_them(experiment: Path, tmp_path: Path) -> None:
    """Rows added by config train and evaluate their own agents on the same demos and scenes,
    and more evaluation scenes extend every row's runs; nothing finished is redone, and the
    report holds every row. Any other change is refused. The folder is moved first (manifests
    name agents and sources from their own folder, so a moved experiment resumes). Last in the
    file: it moves the module's folder."""
    moved = tmp_path / "moved"
    shutil.move(experiment, moved)
    experiment = moved
    old = json.loads((experiment / "results.json").read_text())
    files = sorted(experiment.rglob("*.mcap")) + sorted(experiment.rglob("*.pt"))
    before = {p: p.stat().st_mtime_ns for p in files}
    config = tmp_path / "more.json"
    scenes = QUICK["eval_episodes"] + 1
    config.write_text(json.dumps({"ablations": [*QUICK["ablations"], "slots8"], "eval_episodes": scenes}))
    proc = _rolldeck("experiment", "bc-pour", "--quick", "--config", str(config), "--out", str(experiment), "--workers", "2")
    assert proc.returncode == 0, proc.stderr[-2000:]
    said = proc.stderr + proc.stdout
    assert "ablations: adding slots8" in said and f"eval_episodes: growing from {scenes - 1} to {scenes}" in said
    assert {p: p.stat().st_mtime_ns for p in files} == before
    results = json.loads((experiment / "results.json").read_text())
    by = {e["name"]: e for e in results["encoders"]}
    assert by["slots8"]["size"] == 8 * 228 and len(by["slots8"]["seeds"]) == QUICK["agents"]
    seeds = {e["seed"] for e in by["slots8"]["seeds"][0]["episodes"]}
    assert seeds == {e["seed"] for e in by["slots"]["seeds"][0]["episodes"]}  # the same scenes
    assert len(seeds) == scenes
    for entry in old["encoders"]:  # the old scenes kept, one new scene per agent after them
        for was, now in zip(entry["seeds"], by[entry["name"]]["seeds"], strict=True):
            assert now["episodes"][: scenes - 1] == was["episodes"] and len(now["episodes"]) == scenes
    config.write_text(json.dumps({"ablations": ["slots8"]}))  # dropping rows is another config
    proc = _rolldeck("experiment", "bc-pour", "--quick", "--config", str(config), "--out", str(experiment))
    assert proc.returncode == 1 and "another config" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
