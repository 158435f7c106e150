"""`rolldeck experiment affordances --quick` end to end: real act episodes, the SOLV stages
trained, every row's slots recorded, and a report whose every cell is recomputed here from
the files (the items from the recordings, the scores with mcap and scikit-learn only; the
intervals clustered by test episode from scikit-learn's scores with per-episode weights)."""

from __future__ import annotations

import datetime as dt
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from scipy import stats
from sklearn.metrics import f1_score, precision_score, recall_score
from statsmodels.stats.multitest import multipletests

from analysis.replay import open_episode, open_run
from analysis.stats import VERDICTS
from analysis.stats import intervals as iv
from analysis.studies import affordance_pairs as pairs_lib
from analysis.studies.affordances import compute
from analysis.studies.manifest import AffordancesLayout, read_experiment
from pipelines.errors import PipelineError
from pipelines.experiments.affordances import CLAIMS, QUICK, AffordancesConfig


def _rolldeck(*args: str, timeout: float = 900) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "pipelines.cli", *args], capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope="module")
def experiment(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("aff") / "exp"
    proc = _rolldeck("experiment", "affordances", "--quick", "--out", str(out))
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out


def _predictions(path: Path) -> dict[tuple[str, int, str], np.ndarray]:
    with path.open("rb") as f:
        reader = make_reader(f)
        return {(d["row"], d["seed"], d["part"]): np.array(d["probabilities"])
                for d in (json.loads(m.data) for _, _, m in reader.iter_messages(topics=["/eval/predictions"]))}


def _tune(y: np.ndarray, p: np.ndarray) -> np.ndarray:
    grid = sorted(np.round(np.arange(0.05, 0.951, 0.05), 2), key=lambda x: abs(x - 0.5))
    out = []
    for j in range(y.shape[1]):
        f1s = [f1_score(y[:, j], p[:, j] > th, zero_division=0) for th in grid]
        out.append(grid[int(np.argmax(np.array(f1s) > max(f1s) - 1e-12))])
    return np.array(out)


SKLEARN = {"recall": recall_score, "precision": precision_score, "f1": f1_score}


def _figure(metric: str, y: np.ndarray, d: np.ndarray, w: np.ndarray) -> float:
    """A Table 23 figure of decisions `d` with item weights `w` (scikit-learn's macro scores)."""
    if metric == "accuracy":
        return float(np.average((d == y.astype(bool)).mean(axis=1), weights=w))
    return float(SKLEARN[metric](y, d, average="macro", zero_division=0, sample_weight=w))


def _row(metric: str, y: np.ndarray, decisions: list[np.ndarray], episode: np.ndarray, g: int) -> tuple[float, np.ndarray]:
    """(the row's mean over heads, (G,) each test episode's influence on it): the derivative
    in that episode's weight, numerically."""
    value = lambda w: np.mean([_figure(metric, y, d, w[episode]) for d in decisions])  # noqa: E731
    h, u = 1e-6, np.zeros(g)
    for c in range(g):
        up, down = np.ones(g), np.ones(g)
        up[c], down[c] = 1 + h, 1 - h
        u[c] = (value(up) - value(down)) / (2 * h)
    return value(np.ones(g)), u


def _se(u: np.ndarray) -> float:
    return math.sqrt(u.size / (u.size - 1) * float(np.sum(u * u)))


def _episodes(experiment: Path, split: str, pairs: dict) -> list[str]:
    """The split's test episodes holding items, in splits.json order ("<role>/<file>")."""
    lay = AffordancesLayout.build(seeds=QUICK["seeds"])
    used = {f"{it['role']}/{it['episode']}" for fam in pairs["families"].values() for it in fam["test"]}
    test = json.loads((experiment / lay.splits).read_text())[split]["test"]
    return [f"{r}/{f}" for r, f in test if f"{r}/{f}" in used]


def _tuned(experiment: Path, split: str, row: str) -> tuple[np.ndarray, list[np.ndarray], np.ndarray, int]:
    """(test targets, each head's tuned test decisions, each item's episode index, G)."""
    lay = AffordancesLayout.build(seeds=QUICK["seeds"])
    pairs = json.loads((experiment / lay.pairs[split]).read_text())
    probs = _predictions(experiment / lay.predictions[split])
    items = pairs["families"][pairs_lib.ROW_FAMILY[row]]
    y_val = np.array([it["target"] for it in items["val"]])
    y = np.array([it["target"] for it in items["test"]])
    episodes = _episodes(experiment, split, pairs)
    episode = np.array([episodes.index(f"{it['role']}/{it['episode']}") for it in items["test"]])
    decisions = [probs[row, s, "test"] > _tune(y_val, probs[row, s, "val"]) for s in range(QUICK["seeds"])]
    return y, decisions, episode, len(episodes)


def test_intervals_cluster_at_the_test_episode(experiment: Path) -> None:
    """Each row's interval: t on G - 1 df (logit scale, inside [0, 1]) around the cluster-robust
    SE of the items clustered by test episode; the ± is the std over heads."""
    results = json.loads((experiment / "results.json").read_text())
    for split in AffordancesLayout.SPLITS:
        for row, got in results["splits"][split]["rows"].items():
            y, decisions, episode, g = _tuned(experiment, split, row)
            assert g == got["n_episodes"] >= 2  # the quick preset tests on two episodes per split
            for metric in ("recall", "precision", "f1", "accuracy"):
                cell = got["summary"]["tuned"][metric]
                mean, u = _row(metric, y, decisions, episode, g)
                se = _se(u)
                assert cell["mean"] == pytest.approx(mean, abs=1e-9) and cell["se"] == pytest.approx(se, abs=1e-6)
                assert cell["std"] == pytest.approx(np.std([_figure(metric, y, d, np.ones(len(y))) for d in decisions],
                                                           ddof=1), abs=1e-9)
                if se > 1e-9 and 0 < mean < 1:
                    low, high = iv.logit_t_interval(mean, se, g - 1, 0.95, (0.0, 1.0))
                    assert (cell["low"], cell["high"]) == pytest.approx((low, high), abs=1e-5), (split, row, metric)
                assert 0 <= cell["low"] <= cell["high"] <= 1


def test_table_23_is_one_family_against_spatial_holm_across_both_splits(experiment: Path) -> None:
    results = json.loads((experiment / "results.json").read_text())
    rows = [c for split in AffordancesLayout.SPLITS for c in results["splits"][split]["comparisons"]]
    fam = results["families"]["table23"]
    assert fam["size"] == len(rows) == 4 * 4 * 2 and fam["correction"] == "holm" and "spatial" in fam["name"]
    assert {c["a"] for c in rows} == {"spatial"} and {c["b"] for c in rows} == {"temporal", "oace", "supervised",
                                                                                  "random_cnn"}
    p = []
    for c in rows:
        split, metric = c["figure"].split("/")
        y_b, d_b, e_b, g = _tuned(experiment, split, c["b"])
        y_a, d_a, e_a, _ = _tuned(experiment, split, "spatial")
        mean_b, u_b = _row(metric, y_b, d_b, e_b, g)
        mean_a, u_a = _row(metric, y_a, d_a, e_a, g)
        est, se = mean_b - mean_a, _se(u_b - u_a)
        assert c["estimate"] == pytest.approx(est, abs=1e-9) and c["se"] == pytest.approx(se, abs=1e-6)
        assert c["n_clusters"] == g and c["paired"] and c["unit"] == "episode"
        if se > 1e-9:
            assert c["p"] == pytest.approx(2 * stats.t.sf(abs(est) / se, g - 1), rel=1e-3, abs=1e-6)
            half = stats.t.ppf(1 - 0.05 / fam["size"] / 2, g - 1) * se
            assert (c["low_adjusted"], c["high_adjusted"]) == pytest.approx((est - half, est + half), rel=1e-3,
                                                                            abs=1e-5)
        p.append(c["p"])
    assert [c["p_adjusted"] for c in rows] == pytest.approx(list(multipletests(p, method="holm")[1]))
    for c in rows:
        clear = c["low_adjusted"] > 0 or c["high_adjusted"] < 0
        assert c["resolved"] == (c["p_adjusted"] < 0.05 and clear)


def test_hypotheses_are_fixed_before_the_evaluation_and_judged(experiment: Path) -> None:
    reg = read_experiment(experiment).registration
    assert [{k: h[k] for k in ("compare", "metric", "direction", "margin")} for h in reg.hypotheses] == list(CLAIMS)
    began = dt.datetime.fromisoformat(reg.evaluated_at)
    lay = AffordancesLayout.build(seeds=QUICK["seeds"])
    assert all(dt.datetime.fromisoformat(h["fixed_at"]) <= began for h in reg.hypotheses)
    first = min((experiment / p).stat().st_mtime for p in lay.predictions.values())
    assert began.timestamp() <= first  # the evaluation began before any test prediction existed
    results = json.loads((experiment / "results.json").read_text())
    doc = results["hypotheses"]
    assert doc["evaluated_at"] == reg.evaluated_at and doc["note"] == "" and doc["family"]["size"] == 2
    video = {c["b"]: c for c in results["splits"]["video"]["comparisons"] if c["figure"] == "video/f1"}
    for h in doc["hypotheses"]:
        assert h["verdict"]["verdict"] in VERDICTS and h["verdict"]["verdict"] != "exploratory"
        row = h["compare"].split(" - ")[0]
        assert h["test"]["estimate"] == pytest.approx(video[row]["estimate"])
        assert h["test"]["se"] == pytest.approx(video[row]["se"])
    html = (experiment / "report.html").read_text()
    assert "Pre-registered hypotheses" in html and reg.hypotheses[0]["fixed_at"] in html and reg.evaluated_at in html
    assert "evaluate" in read_experiment(experiment).stages


def test_sets_used_for_selection_are_recorded_and_labelled(experiment: Path) -> None:
    lay = AffordancesLayout.build(seeds=QUICK["seeds"])
    splits = json.loads((experiment / lay.splits).read_text())
    reg = read_experiment(experiment).registration
    thresholds = next(s for s in reg.selection if s.chose == "decision thresholds per head")
    assert thresholds.set == "validation episodes"
    assert sorted(thresholds.items) == sorted(f"{lay.runs[r]}/{f}" for part in splits.values() for r, f in part["val"])
    results = json.loads((experiment / "results.json").read_text())
    # the quick preset's video scenes 40002 and 40004 were test scenes of the full preset's earlier runs (the hue join)
    hue = [s for s in reg.selection if "hue_join" in s.chose]
    assert hue and set(hue[0].items) == {"runs/video/episode_0002.mcap", "runs/video/episode_0004.mcap"}
    tests = {split: {f"{lay.runs[r]}/{f}" for r, f in part["test"]} for split, part in splits.items()}
    for split, tables in results["splits"].items():
        want = "used for selection" if any(tests[split] & set(s.items) for s in reg.selection) else "held out"
        assert tables["selection"]["status"] == want
    assert results["splits"]["object"]["selection"]["status"] == "held out"
    assert "were <b>used for selection</b>, not held out" in (experiment / "report.html").read_text()


def test_every_cell_is_recomputed_from_the_files(experiment: Path) -> None:
    results = json.loads((experiment / "results.json").read_text())
    lay = AffordancesLayout.build(seeds=QUICK["seeds"])
    for split in AffordancesLayout.SPLITS:
        pairs = json.loads((experiment / lay.pairs[split]).read_text())
        probs = _predictions(experiment / lay.predictions[split])
        for row, got in results["splits"][split]["rows"].items():
            items = pairs["families"][pairs_lib.ROW_FAMILY[row]]
            y_val = np.array([it["target"] for it in items["val"]])
            y_test = np.array([it["target"] for it in items["test"]])
            assert len(got["seeds"]) == QUICK["seeds"]
            for entry in got["seeds"]:
                th = _tune(y_val, probs[row, entry["seed"], "val"])
                assert np.allclose(th, entry["thresholds"])
                d = probs[row, entry["seed"], "test"] > th
                want = {"recall": recall_score(y_test, d, average="macro", zero_division=0),
                        "precision": precision_score(y_test, d, average="macro", zero_division=0),
                        "f1": f1_score(y_test, d, average="macro", zero_division=0),
                        "accuracy": float((d == y_test.astype(bool)).mean())}
                for key, value in want.items():
                    assert entry["tuned"][key] == pytest.approx(value, abs=1e-9), (split, row, key)
                assert entry["tuned"]["per_label_f1"] == pytest.approx(
                    f1_score(y_test, d, average=None, zero_division=0).tolist(), abs=1e-9)
            mean = np.mean([e["tuned"]["f1"] for e in got["seeds"]])
            assert got["summary"]["tuned"]["f1"]["mean"] == pytest.approx(mean)
    html = (experiment / "report.html").read_text()
    assert "video-based split" in html and "object-based split" in html and "OAcE_SOLV" in html


def test_slot_iterations_ablation_is_recomputed_and_iterations_change_the_slots(experiment: Path) -> None:
    results = json.loads((experiment / "results.json").read_text())
    lay = AffordancesLayout.build(seeds=QUICK["seeds"], iterations=QUICK["iterations"])
    assert sorted(results["iterations"], key=int) == [str(n) for n in QUICK["iterations"]]
    slots = {}
    for n in QUICK["iterations"]:
        files = lay.iterations[n]
        pairs = json.loads((experiment / files["pairs"]).read_text())
        probs = _predictions(experiment / files["predictions"])
        items = pairs["families"]["solv"]
        y_val = np.array([it["target"] for it in items["val"]])
        y_test = np.array([it["target"] for it in items["test"]])
        for row in AffordancesLayout.ITERATION_ROWS:
            f1s = []
            for seed in range(QUICK["seeds"]):
                d = probs[row, seed, "test"] > _tune(y_val, probs[row, seed, "val"])
                f1s.append(f1_score(y_test, d, average="macro", zero_division=0))
            got = results["iterations"][str(n)]["rows"][row]["summary"]["tuned"]["f1"]["mean"]
            assert got == pytest.approx(np.mean(f1s), abs=1e-9), (n, row)
        run = open_run(experiment / files["annotated"])
        with open_episode(run.episode_paths[0]) as ep:
            assert ep.slot_variants() == ["oace", "temporal"]
            spatial = ep.slots(step=3)
            assert spatial.source.model == f"solv_spatial@{n}it"
            slots[n] = spatial.slots
    assert not np.allclose(slots[QUICK["iterations"][0]], slots[QUICK["iterations"][-1]])
    assert "slot-iterations ablation" in (experiment / "report.html").read_text()


def test_viewer_run_scores_every_variant_with_its_rows_head(experiment: Path) -> None:
    """The viewer's copy of the test episodes: each SOLV row's seed-0 head scored that row's
    slots at record time; the probabilities are that head applied to the recorded slots."""
    import torch

    from pipelines.models.registry import load_checkpoint

    lay = AffordancesLayout.build(seeds=QUICK["seeds"], iterations=QUICK["iterations"])
    splits = json.loads((experiment / lay.splits).read_text())
    run = open_run(experiment / lay.viewer)
    assert len(run.episode_paths) == len(splits["video"]["test"])
    with open_episode(run.episode_paths[0]) as ep:
        assert ep.slot_variants() == ["oace", "temporal"] and ep.affordance_variants() == ["oace", "temporal"]
        for row, variant in (("spatial", None), ("temporal", "temporal"), ("oace", "oace")):
            head, _ = load_checkpoint(experiment / lay.heads["video"][row][0], expect="affordance")
            head.eval()
            slots, aff = ep.slots(step=4, variant=variant), ep.affordances(step=4, variant=variant)
            assert aff is not None and aff.source.model == f"acm_{row}"
            with torch.no_grad():
                want = head(torch.from_numpy(np.array(slots.slots))).probabilities.numpy()
            np.testing.assert_allclose(aff.probabilities, want, atol=1e-6)


def test_items_are_algorithm_3_on_the_recorded_masks(experiment: Path) -> None:
    lay = AffordancesLayout.build(seeds=QUICK["seeds"])
    pairs = json.loads((experiment / lay.pairs["video"]).read_text())
    items = pairs["families"]["solv"]["test"]
    assert any(sum(it["target"]) > 0 for it in items) and any(sum(it["target"]) == 0 for it in items)
    for it in items[:6]:
        with open_episode(experiment / lay.annotated[it["role"]] / it["episode"]) as ep:
            seg = ep.frame("close", step=it["step"]).segmentation
            hard = ep.slots(step=it["step"]).masks.argmax(axis=0)
            target = ep.info.config["task_facts"]["target_instance_id"]
            claims = np.bincount(hard[seg == target], minlength=8)
            if sum(it["target"]):
                assert it["slot"] == int(claims.argmax())
                kind = {o.instance_id: o for o in ep.info.objects}[target]
                assert it["target"] == list(kind.affordances) and it["kind"] == kind.kind
            else:
                assert it["slot"] != int(claims.argmax())


def test_annotated_runs_hold_every_row_and_object_split_kinds_are_apart(experiment: Path) -> None:
    lay = AffordancesLayout.build(seeds=QUICK["seeds"])
    cfg = AffordancesConfig(**QUICK)
    for role, n in zip(("video", "kinds_a", "kinds_b"), cfg.episodes, strict=True):
        run = open_run(experiment / lay.annotated[role])
        assert len(run.episode_paths) == n
        with open_episode(run.episode_paths[0]) as ep:
            assert ep.slot_variants() == ["oace", "random_cnn", "supervised", "temporal"]
            base = [s for _, s in ep.iter_slots()]
            temporal = [s for _, s in ep.iter_slots("temporal")]
            assert len(base) == len(temporal) == ep.num_steps
            assert temporal[0].masks.shape == (8, 0, 0) and base[0].masks.shape[0] == 8
            assert not np.allclose(temporal[3].slots, base[3].slots)
    pairs = json.loads((experiment / lay.pairs["object"]).read_text())
    train_kinds = {it["kind"] for it in pairs["families"]["solv"]["train"] if it["kind"]}
    test_kinds = {it["kind"] for it in pairs["families"]["solv"]["test"] if it["kind"]}
    assert train_kinds and test_kinds and not train_kinds & test_kinds
    assert read_experiment(experiment).layout is not None


def test_rerun_resumes_without_redoing_anything(experiment: Path) -> None:
    before = {p: p.stat().st_mtime_ns for p in experiment.rglob("*.pt")}
    proc = _rolldeck("experiment", "affordances", "--quick", "--out", str(experiment))
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert {p: p.stat().st_mtime_ns for p in experiment.rglob("*.pt")} == before


def test_record_encoder_solv_matches_the_batched_stages(experiment: Path, tmp_path: Path) -> None:
    """Online, the temporal slots of frame t are written once frame t + T//2 is in; they
    equal the batched computation over the whole recorded episode (clamped at both ends)."""
    import torch

    from pipelines.solv_encoder import SolvEncoder

    models = experiment / "models"
    names = {"solv_spatial": "solv_spatial", "temporal_binder": "temporal_binder", "oace": "oace"}
    flags = [f for name, file in names.items() for f in ("--checkpoint", f"{name}={models / file}.pt")]
    proc = _rolldeck("record", "--task", "act", "--episodes", "1", "--out", str(tmp_path / "rec"), "--camera", "close",
                     "--resolution", "32", "--seconds", "1.5", "--image-format", "png", "--encoder", "solv", *flags)
    assert proc.returncode == 0, proc.stderr[-2000:]
    with open_episode(tmp_path / "rec" / "episode_0000.mcap") as ep:
        assert ep.slot_variants() == ["oace", "temporal"]
        base = [s for _, s in ep.iter_slots()]
        online = {v: [s.slots for _, s in ep.iter_slots(v)] for v in ("oace", "temporal")}
        frames = [f for _, f in ep.iter_frames("close")]
    rgb, depth = np.stack([f.rgb for f in frames]), np.stack([f.depth for f in frames])
    assert len(base) == len(online["temporal"]) == len(online["oace"]) == len(rgb)
    encoder = SolvEncoder("close", {name: models / f"{file}.pt" for name, file in names.items()})
    assert encoder.needs_depth  # the binder starts from each frame's depth segments
    with pytest.raises(PipelineError, match="no depth frames"):
        encoder(torch.zeros(1, 3, 32, 32), 0, (32, 32), None)
    x = torch.from_numpy(rgb).permute(0, 3, 1, 2).float() / 255.0
    batched = encoder.episode(x, rgb.shape[1:3], depth)
    for i, (spatial, oace, temporal) in enumerate(batched):
        np.testing.assert_allclose(spatial.slots, base[i].slots, atol=1e-4)
        np.testing.assert_allclose(oace.slots, online["oace"][i], atol=1e-4)
        np.testing.assert_allclose(temporal.slots, online["temporal"][i], atol=1e-4)
    refused = _rolldeck("record", "--task", "act", "--episodes", "1", "--out", str(tmp_path / "both"),
                        "--encoder", "solv", "--encoder", "slots", *flags)
    assert refused.returncode != 0 and len(refused.stderr.strip().splitlines()) == 1


def test_solv_refuses_frame_every(tmp_path: Path) -> None:
    proc = _rolldeck("record", "--task", "act", "--episodes", "1", "--out", str(tmp_path / "r"), "--encoder", "solv",
                     "--frame-every", "2")
    assert proc.returncode == 2 and "consecutive" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_a_folder_from_before_registration_is_exploratory_and_resumes_late(experiment: Path) -> None:
    """Last (it rewrites the folder's manifest): without a registration every hypothesis is
    exploratory ("folder predates registration"); resumed, the folder dates its evaluation by
    its first predictions, so the hypotheses fixed now are late, hence exploratory too."""
    path = experiment / "experiment.json"
    doc = json.loads(path.read_text())
    old = {k: v for k, v in doc.items() if k != "registration"}
    old["config"] = {k: v for k, v in doc["config"].items() if k not in ("hypotheses", "correction")}
    path.write_text(json.dumps(old))
    results = compute(experiment)
    assert results["hypotheses"]["note"] == "folder predates registration"
    assert results["hypotheses"]["hypotheses"] == []  # the old config held none
    assert {t["selection"]["status"] for t in results["splits"].values()} == {"not recorded"}
    before = {p: p.stat().st_mtime_ns for p in experiment.rglob("*.pt")}
    proc = _rolldeck("experiment", "affordances", "--quick", "--out", str(experiment))
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert {p: p.stat().st_mtime_ns for p in experiment.rglob("*.pt")} == before
    reg = read_experiment(experiment).registration
    assert len(reg.late()) == 2 and reg.evaluated_at is not None
    verdicts = json.loads((experiment / "results.json").read_text())["hypotheses"]["hypotheses"]
    assert [v["verdict"]["verdict"] for v in verdicts] == ["exploratory", "exploratory"]
    assert all(v["verdict"]["reason"].startswith("demoted") for v in verdicts)
