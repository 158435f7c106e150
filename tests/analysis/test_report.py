"""`rolldeck report` and `compare` end to end, parallel evaluation, and bad input."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import pytest
from perception_helpers import RECORDINGS, copy_plain_run, make_perception_run
from rolldeck_test_helpers import run_cli

from analysis import batch
from analysis.batch import evaluate_paths, evaluate_runs
from analysis.episode_eval import EvalOptions, evaluate_episode
from pipelines.cli import main
from tests.fakes.perception import copy_with_perception


@pytest.fixture(scope="module")
def perception_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_perception_run(tmp_path_factory.mktemp("perc") / "run", nan_latent_steps=(3,))


def test_report_writes_metrics_and_self_contained_html(
    perception_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "rep"
    code = main(["report", str(perception_run), str(RECORDINGS / "push_1obj"), "-o", str(out),
                 "--no-progress", "--tune-thresholds", "0.34"])  # fmt: skip
    assert code == 0
    assert str(out / "report.html") in capsys.readouterr().out
    doc = json.loads((out / "metrics.json").read_text())
    assert [Path(r["path"]).name for r in doc["runs"]] == ["run", "push_1obj"]
    run = doc["runs"][0]
    assert len(run["episode_paths"]) == 3 and all(Path(p).exists() for p in run["episode_paths"])
    assert run["policy_summary"]["episodes"] == 3
    seg = run["segmentation"]
    assert 0.5 < seg["object_fg_ari"] <= 1.0 and seg["frames"] == 101 + 101 + 281
    assert run["affordance"]["validation_episodes"] and len(run["affordance"]["f1"]) == 5
    assert run["latents"]["mlp_vae"]["n_nonfinite"] == 3  # step 3 of each episode is NaN
    assert doc["runs"][1]["segmentation"] is None  # plain fixture: no perception
    ep = doc["episodes"][0]
    assert ep["episode"]["time_to_first_sphere_s"] == pytest.approx(5.8)
    page = (out / "report.html").read_text()
    assert "http://" not in page and "https://" not in page and "<script" not in page
    assert len(re.findall(r'src="data:image/png;base64,', page)) >= 8
    assert "rolldeck view " in page and "--episode" in page and "--time" in page
    assert "true id &ge; 2" in page  # which ids FG-ARI counts is written in the report


def test_numbers_come_from_the_recordings(tmp_path: Path) -> None:
    r = evaluate_episode(RECORDINGS / "push_1obj" / "episode_0000.mcap")
    assert r["status"] == "ok" and r["segmentation"] is None
    assert r["episode"]["reward"] == pytest.approx(84.70386939491425)
    assert r["episode"]["length"] == 121 and r["episode"]["success"] is True


def test_two_workers_give_the_same_results_as_one(perception_run: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    paths = sorted(perception_run.glob("*.mcap"))
    one = evaluate_paths(paths, EvalOptions())
    monkeypatch.setattr(batch, "MIN_EPISODES_PER_WORKER", 1)  # 3 episodes: workers even so
    monkeypatch.setattr(batch.os, "cpu_count", lambda: 2)
    two = evaluate_paths(paths, EvalOptions(), workers=2)
    assert json.dumps(one, default=str) == json.dumps(two, default=str)


def test_workers_only_when_they_pay(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(batch.os, "cpu_count", lambda: 2)
    per = batch.MIN_EPISODES_PER_WORKER
    assert batch.useful_workers(2, 2 * per - 1) == 1 and batch.useful_workers(2, 2 * per) == 2
    assert batch.useful_workers(8, 100 * per) == 2, "never more workers than CPUs"
    paths = sorted((RECORDINGS / "push_policy").glob("*.mcap"))  # 12 episodes: no pool
    monkeypatch.setattr(batch, "worker_pool", lambda *a, **kw: pytest.fail("forked"))
    results = evaluate_paths(paths, EvalOptions(perception=False), workers=2)
    assert [r["status"] for r in results] == ["ok"] * 12


def test_ray_runs_the_same_work(perception_run: Path) -> None:
    ray = pytest.importorskip("ray", reason="ray (the [ray] extra) is not installed")
    ray.init(address="local", num_cpus=1, include_dashboard=False, log_to_driver=False)  # never a leftover cluster
    try:
        paths = sorted(perception_run.glob("*.mcap"))[:2]
        got = evaluate_paths(paths, EvalOptions(perception=False), ray_address="auto")
    finally:
        ray.shutdown()
    want = evaluate_paths(paths, EvalOptions(perception=False))
    assert [g["episode"] for g in got] == [w["episode"] for w in want]


def test_damaged_and_incomplete_episodes_are_reported_and_skipped(tmp_path: Path) -> None:
    run = copy_plain_run("pour", tmp_path / "run")
    data = (run / "episode_0001.mcap").read_bytes()
    (run / "episode_0001.mcap").write_bytes(data[: len(data) // 2])
    copy_with_perception(RECORDINGS / "pour" / "episode_0000.mcap", run / "episode_0002.mcap",
                         finish=False)  # fmt: skip
    assert (run / "episode_0002.mcap.partial").exists()
    (res,) = evaluate_runs([run])
    assert [Path(e["path"]).name for e in res.episodes] == ["episode_0000.mcap"]
    assert [Path(p).name for p, _ in res.damaged] == ["episode_0001.mcap"]
    assert [Path(p).name for p in res.incomplete] == ["episode_0002.mcap.partial"]
    result = run_cli("report", run, "-o", tmp_path / "rep", "--no-progress")
    assert result.returncode == 0, result.stderr
    assert "skipped damaged episode" in result.stderr and "episode_0001.mcap" in result.stderr
    assert "skipped incomplete episode" in result.stderr and "Traceback" not in result.stderr
    doc = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    assert doc["runs"][0]["policy_summary"]["episodes"] == 1
    assert len(doc["runs"][0]["damaged"]) == 1 and len(doc["runs"][0]["incomplete"]) == 1


def _one_line_error(capsys: pytest.CaptureFixture[str], *argv: str | Path) -> str:
    code = main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert code == 1, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def test_bad_input_gets_one_clear_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    assert "no episodes" in _one_line_error(capsys, "report", empty, "-o", tmp_path / "o")
    line = _one_line_error(
        capsys, "report", RECORDINGS / "pour", "-o", tmp_path / "o", "--segmentation", "require"
    )
    assert "run has no slot masks" in line
    assert "no such" in _one_line_error(capsys, "compare", tmp_path / "nope", RECORDINGS / "pour")
    with pytest.raises(SystemExit) as usage:
        main(["report", str(RECORDINGS / "pour"), "-o", str(tmp_path / "o"), "--workers", "0"])
    assert usage.value.code == 2 and "--workers" in capsys.readouterr().err


def test_compare_flags_differences_beyond_the_spread(perception_run: Path, tmp_path: Path) -> None:
    noisy = make_perception_run(tmp_path / "noisy", noise=0.4)
    from analysis.compare import compare_docs, side_figures  # noqa: PLC0415
    from analysis.report import BatchOptions, compute  # noqa: PLC0415

    batch = BatchOptions(progress=False)  # library code takes typed options, not argparse
    a = compute(batch, [perception_run])[1]
    b = compute(batch, [noisy])[1]
    rows = {r["figure"]: r for r in compare_docs(a, b)}
    assert rows["segmentation/object_fg_ari"]["diff"] < -0.1
    assert rows["mean_reward"]["diff"] == pytest.approx(0.0)
    assert rows["mean_reward"]["exceeds"] is False and rows["mean_reward"]["spread"].startswith(
        "1.96"
    )
    assert side_figures(a)["segmentation/object_fg_ari"][2] == "none"
    two_seeds = {"runs": a["runs"] + b["runs"]}
    value, spread, kind = side_figures(two_seeds)["segmentation/object_fg_ari"]
    assert kind == "seeds" and spread is not None and math.isfinite(spread)


def test_compare_command_on_two_fixture_runs(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["compare", str(RECORDINGS / "push_1obj"), str(RECORDINGS / "push_3obj"),
                 "--no-progress", "--json"])  # fmt: skip
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    rows = {r["figure"]: r for r in doc["rows"]}
    assert rows["mean_reward"]["a"] == pytest.approx(84.70386939491425)
    assert rows["mean_reward"]["exceeds"] is None  # one episode a side: no spread to judge by
    tests, matching = doc["episode_tests"]["tests"], doc["episode_tests"]["matching"]
    assert matching["family"]["size"] == len(tests) and matching["design"]["top"] == "episode"
    assert {t["verdict"] for t in tests} == {"UNDERPOWERED"}  # one episode a side: one cluster each


def test_report_plots_training_curves(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from recorder.training_run import TrainingRunWriter  # noqa: PLC0415

    with TrainingRunWriter(tmp_path / "vae.train.mcap", {"model": "mlp_vae"}) as w:
        for epoch in range(3):
            w.log(epoch, {"train/loss": 10.0 - epoch, "val/loss": 11.0 - epoch})
        w.finish()
    out = tmp_path / "rep"
    code = main(["report", str(RECORDINGS / "push_1obj"), "-o", str(out), "--no-progress",
                 "--training", str(tmp_path / "vae.train.mcap")])  # fmt: skip
    assert code == 0
    assert "<h2>Training curves</h2><img" in (out / "report.html").read_text()
