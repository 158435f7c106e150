"""The affordance study's report (Table 23's form), recomputed from an experiment folder's files.

Inputs: the Algorithm-3 items (`datasets/pairs_<split>.json`, themselves recomputed from the
annotated recordings by `analysis.studies.affordance_pairs`), every head's validation and
test probabilities (`eval/<split>_predictions.mcap`), and, for the linear probes, the
rows' slot vectors read from the annotated recordings.

Per split, row and head seed: a decision threshold per affordance tuned on the validation
episodes to maximise that head's F1 (as the thesis did; those episodes are thereby used for
selection and never quoted), and the fixed 0.5 beside it; on test, macro recall, precision,
F1 over the five affordances, accuracy (the share of right item x affordance decisions), and
per-affordance F1.

The design (`analysis.studies.affordance_stats`): the unit is the item, the test episode the
cluster, head seeds a crossed random level. A row shows the mean over its heads, the std over
heads (±) and the 95% interval over test episodes with the heads fixed (cluster-robust t
around the linearised SE, on the logit scale; the cluster bootstrap's interval beside it in
results.json). The
comparisons are Table 23's family (`FAMILY`): every row against the spatial row, paired on
the test episode, on the four metrics and both splits, corrected together (the config's
`correction`); only that family's adjustment calls a row resolved. The folder's
pre-registered hypotheses get their verdicts (`analysis.studies.verdicts`); everything else
is exploratory. A table on episodes the folder's registration lists as used to choose
anything says so.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.table import Table

from analysis.formatting import json_safe
from analysis.metrics.segmentation import (
    mean_best_overlap,
    segmentation_scores,
    video_object_fg_ari,
)
from analysis.output_files import replace_files
from analysis.replay import open_episode
from analysis.stats import Design, Difference, Family, Observations, estimate_mean
from analysis.studies import affordance_pairs as pairs_lib
from analysis.studies import affordance_stats as st
from analysis.studies.manifest import AffordancesLayout, read_layout
from analysis.studies.paired import family_doc, family_rows
from analysis.studies.selection import selection_of
from analysis.studies.verdicts import MakeTest, design_sentence, judge_study, print_hypotheses
from analysis.training_runs import read_prediction_run

THRESHOLDS = np.round(np.arange(0.05, 0.951, 0.05), 2)
"""Candidate decision thresholds tuned on validation."""
BASELINE = "spatial"
"""The row every other row of Table 23 is compared with (the thesis's spatial slots)."""
COMPARED = ("temporal", "oace", "supervised", "random_cnn")
"""Rows compared with BASELINE (difference = row - spatial)."""
FAMILY = "table 23: every row - spatial (tuned thresholds; recall, precision, F1, accuracy; video + object splits)"
TEST = ("paired on the test episode: cluster-robust t on episodes - 1 df around the linearised SE; beside it the "
        "cluster bootstrap (whole episodes drawn jointly for both rows) and the swap p (the rows' outcomes swapped "
        "within whole episodes, exact over all 2^G swaps up to 16 episodes)")
SPLIT_SEEDS = {"video": 0, "object": 1}
"""Seed of each split's bootstrap draws and Monte Carlo swaps."""


def scores(targets: np.ndarray, decisions: np.ndarray) -> dict[str, Any]:
    """Macro recall, precision, F1, accuracy and per-label F1 of (N, L) 0/1 decisions."""
    t, d = targets.astype(bool), decisions.astype(bool)
    tp = (t & d).sum(0).astype(float)
    precision = np.divide(tp, d.sum(0), out=np.zeros_like(tp), where=d.sum(0) > 0)
    recall = np.divide(tp, t.sum(0), out=np.zeros_like(tp), where=t.sum(0) > 0)
    f1 = np.divide(2 * precision * recall, precision + recall, out=np.zeros_like(tp), where=precision + recall > 0)
    return {"recall": float(recall.mean()), "precision": float(precision.mean()), "f1": float(f1.mean()),
            "accuracy": float((t == d).mean()), "per_label_f1": f1.tolist()}


def tune(targets: np.ndarray, probabilities: np.ndarray) -> np.ndarray:
    """(L,) per-label thresholds maximising each label's F1 on validation (ties: nearest 0.5)."""
    out = np.full(targets.shape[1], 0.5)
    for j in range(targets.shape[1]):
        best = -1.0
        for th in sorted(THRESHOLDS, key=lambda x: abs(x - 0.5)):
            f1 = scores(targets[:, j : j + 1], probabilities[:, j : j + 1] > th)["f1"]
            if f1 > best + 1e-12:
                best, out[j] = f1, th
    return out


def item_episode(item: dict[str, Any]) -> str:
    """The cluster of an item: its episode, "<role>/<file>"."""
    return f"{item['role']}/{item['episode']}"


@dataclasses.dataclass
class SplitStats:
    """One split's tables and what its tests need.

    Attributes:
        tables: The split's rows (what results.json holds).
        counts: Mode ("tuned", "fixed") -> row -> (S, G, L, 4) confusion counts.
        seeds: Row -> its head seeds (the order of `counts`' first axis).
        weights: (B, G) the split's bootstrap resamples of test episodes.
        episodes: The G test episodes holding items, in splits.json order.
    """

    tables: dict[str, Any]
    counts: dict[str, dict[str, np.ndarray]]
    seeds: dict[str, list[int]]
    weights: np.ndarray
    episodes: list[str]

    def aligned(self, a: str, b: str, mode: str = "tuned") -> tuple[np.ndarray, np.ndarray]:
        """The two rows' counts on the heads' seeds both have (seed k against seed k)."""
        common = [s for s in self.seeds[a] if s in self.seeds[b]]
        return (self.counts[mode][a][[self.seeds[a].index(s) for s in common]],
                self.counts[mode][b][[self.seeds[b].index(s) for s in common]])

    def difference(self, a: str, b: str, metric: str, *, name: str, mode: str = "tuned", seed: int = 0) -> Difference:
        """a - b on `metric`, paired on the test episode (`aligned` heads)."""
        first, second = self.aligned(a, b, mode)
        return st.row_difference(first, second, metric, self.weights, compare=f"{a} - {b}", name=name, seed=seed)

    def bootstrap(self, a: str, b: str, metric: str, mode: str = "tuned") -> tuple[float, float]:
        """The cluster bootstrap's percentile interval of a - b (the episodes drawn jointly)."""
        return st.bootstrap_difference(*self.aligned(a, b, mode), metric, self.weights)


def _summary(per_seed: list[float], est: Any, boot: tuple[float, float]) -> dict[str, Any]:
    """Mean and std over heads, the interval over test episodes and the bootstrap one beside."""
    x = np.asarray(per_seed, float)
    return {"mean": float(x.mean()), "std": float(x.std(ddof=1)) if len(x) > 1 else 0.0, "low": est.low,
            "high": est.high, "se": est.se, "method": est.method, "bootstrap": list(boot),
            "n_episodes": est.n_clusters, "n_items": est.n_units, "note": est.note}


def split_tables(pairs: dict[str, Any], messages: list[dict[str, Any]], test_episodes: list[str],
                 rows_of: tuple[str, ...] = AffordancesLayout.ROWS, *, seed: int = 0) -> SplitStats:
    """Per row: per-seed scores (tuned and 0.5) and their summaries with intervals over the
    test episodes (`test_episodes`: "<role>/<file>", the split's test part)."""
    by: dict[tuple[str, int, str], np.ndarray] = {
        (m["row"], int(m["seed"]), m["part"]): np.asarray(m["probabilities"], float) for m in messages}
    used = {item_episode(it) for family in pairs["families"].values() for it in family["test"]}
    episodes = [e for e in test_episodes if e in used]
    index = {e: i for i, e in enumerate(episodes)}
    weights = st.resample_weights(len(episodes), seed=seed)
    rows: dict[str, Any] = {}
    counts: dict[str, dict[str, np.ndarray]] = {"tuned": {}, "fixed": {}}
    seeds_of: dict[str, list[int]] = {}
    for row in rows_of:
        items = pairs["families"][pairs_lib.ROW_FAMILY[row]]
        val_t = np.array([it["target"] for it in items["val"]], int)
        test_t = np.array([it["target"] for it in items["test"]], int)
        cluster = np.array([index[item_episode(it)] for it in items["test"]], np.int64)
        seeds = sorted({s for r, s, _ in by if r == row})
        if not seeds:
            continue
        per_seed, c = [], {"tuned": [], "fixed": []}
        for s in seeds:
            th = tune(val_t, by[row, s, "val"])
            test_p = by[row, s, "test"]
            decisions = {"tuned": test_p > th, "fixed": test_p > 0.5}
            per_seed.append({"seed": s, "thresholds": th.tolist(), "tuned": scores(test_t, decisions["tuned"]),
                             "fixed": scores(test_t, decisions["fixed"])})
            for mode, d in decisions.items():
                c[mode].append(st.episode_counts(test_t, d, cluster, len(episodes)))
        summary: dict[str, Any] = {}
        for mode in ("tuned", "fixed"):
            counts[mode][row] = np.stack(c[mode])
            summary[mode] = {key: _summary([p[mode][key] for p in per_seed],
                                           st.row_estimate(counts[mode][row], key, n_items=len(test_t)),
                                           st.bootstrap_difference(counts[mode][row], None, key, weights))
                             for key in st.METRICS}
            summary[mode]["per_label_f1"] = np.mean([p[mode]["per_label_f1"] for p in per_seed], axis=0).tolist()
        seeds_of[row] = seeds
        rows[row] = {"family": pairs_lib.ROW_FAMILY[row], "seeds": per_seed, "summary": summary,
                     "n_train": len(items["train"]), "n_val": len(items["val"]), "n_test": len(test_t),
                     "n_episodes": len(episodes)}
    return SplitStats({"rows": rows, "test_episodes": episodes}, counts, seeds_of, weights, episodes)


def linear_probes(root: Path, lay: AffordancesLayout, pairs: dict[str, Any], stats: SplitStats) -> dict[str, Any]:
    """A logistic-regression probe per affordance on each frozen row (tuned thresholds), its
    test F1 with the interval over the split's test episodes."""
    from sklearn.linear_model import LogisticRegression
    from sklearn.preprocessing import StandardScaler

    out = {}
    index = {e: i for i, e in enumerate(stats.episodes)}
    for row in AffordancesLayout.ROWS:
        items = pairs["families"][pairs_lib.ROW_FAMILY[row]]
        annotated = {role: root / path for role, path in lay.annotated.items()}
        x = {part: pairs_lib.item_vectors(annotated, items[part], row) for part in ("train", "val", "test")}
        y = {part: np.array([it["target"] for it in items[part]], int) for part in x}
        scaler = StandardScaler().fit(x["train"])
        probs = {part: np.zeros(y[part].shape) for part in ("val", "test")}
        for j in range(y["train"].shape[1]):
            if len(set(y["train"][:, j])) < 2:
                for part in probs:
                    probs[part][:, j] = float(y["train"][0, j])
                continue
            clf = LogisticRegression(max_iter=2000, C=1.0).fit(scaler.transform(x["train"]), y["train"][:, j])
            for part in probs:
                probs[part][:, j] = clf.predict_proba(scaler.transform(x[part]))[:, 1]
        th = tune(y["val"], probs["val"])
        cluster = np.array([index[item_episode(it)] for it in items["test"]], np.int64)
        counts = st.episode_counts(y["test"], probs["test"] > th, cluster, len(stats.episodes))[None]
        f1 = st.row_estimate(counts, "f1", stats.weights, n_items=len(cluster))
        out[row] = {"tuned": scores(y["test"], probs["test"] > th), "fixed": scores(y["test"], probs["test"] > 0.5),
                    "f1_low": f1.low, "f1_high": f1.high}
    return out


CLIP = 5
"""Frames per clip of the video FG-ARI."""
SEGMENTATION_KEYS = ("object_fg_ari", "multi_object_fg_ari", "miou", "mbo", "video_object_fg_ari")
SEGMENTATION_BOUNDS = {"object_fg_ari": (-1.0, 1.0), "multi_object_fg_ari": (-1.0, 1.0), "miou": (0.0, 1.0),
                       "mbo": (0.0, 1.0), "video_object_fg_ari": (-1.0, 1.0)}
SEGMENTATION_DESIGN = Design(levels=("episode", "item"), unit="item")
"""Frames (or clips) within test episodes, clustered at the episode."""


def segmentation(annotated: dict[str, Path], entries: list[list[str]], every: int,
                 families: tuple[str, ...] = tuple(pairs_lib.FAMILIES)) -> dict[str, Any]:
    """Segmentation of some episodes (role, file) by each mask family, from the annotated
    recordings (`annotated`: role -> folder): object FG-ARI (all frames, and frames with 2+
    objects), mIoU and mBO per frame (every `every`-th step), video object FG-ARI over clips
    of CLIP consecutive steps (slot ids must stay on their object). Each figure is the mean
    over frames (clips) with its 95% cluster-robust t interval over episodes, in range."""
    out: dict[str, dict[str, list[tuple[str, float]]]] = {f: {k: [] for k in SEGMENTATION_KEYS} for f in families}
    for role, name in entries:
        with open_episode(annotated[role] / name) as ep:
            segs = [f.segmentation for _, f in ep.iter_frames("close")]
            for family in families:
                variant = pairs_lib.FAMILIES[family]
                masks = [s.masks.astype(np.float32) / 255.0 for _, s in ep.iter_slots(variant)]
                n = min(len(masks), len(segs))
                figures = out[family]
                for i in range(0, n, every):
                    frame = segmentation_scores(segs[i], masks[i])
                    for key in ("object_fg_ari", "multi_object_fg_ari", "miou"):
                        figures[key].append((name, frame[key]))
                    figures["mbo"].append((name, mean_best_overlap(segs[i], masks[i])))
                for i in range(0, n - CLIP + 1, CLIP):
                    figures["video_object_fg_ari"].append(
                        (name, video_object_fg_ari(np.stack(segs[i : i + CLIP]), np.stack(masks[i : i + CLIP]))))
    return {family: {k: _frame_mean(v, k) for k, v in figures.items()} for family, figures in out.items()}


def _frame_mean(values: list[tuple[str, float]], key: str) -> dict[str, Any]:
    x = np.array([v for _, v in values], np.float64)
    if not np.isfinite(x).any():
        return {"mean": math.nan, "n": 0, "low": math.nan, "high": math.nan, "n_episodes": 0}
    obs = Observations(x, {"episode": np.array([e for e, _ in values]), "item": np.arange(x.size)}, key)
    est = estimate_mean(obs, SEGMENTATION_DESIGN, bounds=SEGMENTATION_BOUNDS[key])
    return {"mean": est.estimate, "n": int(np.isfinite(x).sum()), "low": est.low, "high": est.high,
            "n_episodes": est.n_clusters}


def compute(root: Path) -> dict[str, Any]:
    """The results document (what results.json holds)."""
    manifest, lay = read_layout(root, AffordancesLayout)
    correction = str(manifest.config.get("correction", "holm"))
    reg = manifest.registration
    doc: dict[str, Any] = {"experiment": manifest.experiment, "config": manifest.config,
                           "stages": manifest.stages_json(), "splits": {}, "registration": reg.to_json()}
    splits = json.loads((root / lay.splits).read_text())
    every = int(manifest.config.get("pair_every", 1))
    annotated = {role: root / path for role, path in lay.annotated.items()}
    doc["segmentation"] = segmentation(annotated, splits["video"]["test"], every)
    doc["segmentation_selection"] = selection_of(reg, _files(lay, splits["video"]["test"]))
    by_split: dict[str, SplitStats] = {}
    tests: list[Difference] = []
    meta: list[dict[str, Any]] = []
    for split in AffordancesLayout.SPLITS:
        pairs = json.loads((root / lay.pairs[split]).read_text())
        _, messages = read_prediction_run(root / lay.predictions[split])
        stats = split_tables(pairs, messages, [f"{r}/{f}" for r, f in splits[split]["test"]],
                             seed=SPLIT_SEEDS[split])
        by_split[split] = stats
        tables = stats.tables
        tables["linear_probe"] = linear_probes(root, lay, pairs, stats)
        tables["labels"] = pairs["labels"]
        tables["selection"] = selection_of(reg, _files(lay, splits[split]["test"]))
        tables["design"] = design(tables["rows"], len(stats.episodes))
        doc["splits"][split] = tables
        for row in COMPARED:
            if row in stats.seeds and BASELINE in stats.seeds:
                for metric in st.METRICS:
                    tests.append(stats.difference(row, BASELINE, metric, name=f"{split}/{metric}",
                                                  seed=SPLIT_SEEDS[split]))
                    meta.append({"a": BASELINE, "b": row, "split": split, "figure": f"{split}/{metric}",
                                 "bootstrap": list(stats.bootstrap(row, BASELINE, metric))})
    family = Family(FAMILY, tuple(tests), correction)
    rows = [{**r, "test": TEST} for r in family_rows(family, meta)]
    for split, tables in doc["splits"].items():
        tables["comparisons"] = [r for r in rows if r["split"] == split]
    doc["families"] = {"table23": family_doc(family)}
    doc["hypotheses"] = judge_study(manifest, hypothesis_tests(by_split), correction=correction,
                                    name="affordances pre-registered hypotheses (Table 23)")
    doc["iterations"] = iteration_tables(root, lay, splits, every)
    return doc


def _files(lay: AffordancesLayout, entries: list[list[str]]) -> list[str]:
    """Episode files (role, name) relative to the folder, as the registration lists them."""
    return [f"{lay.runs[role]}/{name}" for role, name in entries]


def design(rows: dict[str, Any], episodes: int) -> dict[str, Any]:
    """A split's design in words, with its counts."""
    heads = sorted({len(r["seeds"]) for r in rows.values()}) or [0]
    items = sorted({r["n_test"] for r in rows.values()}) or [0]
    span = lambda xs: str(xs[0]) if xs[0] == xs[-1] else f"{xs[0]}–{xs[-1]}"  # noqa: E731
    text = design_sentence(
        unit=f"Algorithm-3 item (one slot of one frame; {span(items)} test items per row)",
        levels=[f"test episode ({episodes}, top: its items are one cluster, never independent)",
                f"head seed ({span(heads)} per row, crossed with the episodes)"],
        extra="one encoder seed per row: the ± is over heads; the encoder's seed-to-seed spread is not measured; "
              "the interval is over test episodes with the heads held fixed")
    return {"unit": "item", "levels": ["episode", "head_seed"], "episodes": episodes, "heads": heads, "text": text}


def hypothesis_tests(by_split: dict[str, SplitStats]) -> MakeTest:
    """The tests of hypotheses "a - b" on "<split>/<metric>" (tuned thresholds)."""

    def make(compare: str, metric: str) -> Difference | None:
        parts = [p.strip() for p in compare.split(" - ")]
        split, _, name = metric.partition("/")
        stats = by_split.get(split)
        if stats is None or name not in st.METRICS or len(parts) != 2 or not all(p in stats.seeds for p in parts):
            return None
        d = stats.difference(parts[0], parts[1], name, name=metric, seed=SPLIT_SEEDS[split])
        return dataclasses.replace(d, compare=compare)

    return make


def iteration_tables(root: Path, lay: AffordancesLayout, splits: dict[str, Any], every: int) -> dict[str, Any]:
    """The slot-iterations ablation: per count, SOLV's rows on the video split (tuned
    thresholds) and the spatial masks' segmentation of the test episodes."""
    out: dict[str, Any] = {}
    for n, files in sorted(lay.iterations.items()):
        if not (root / files["predictions"]).is_file():
            continue
        pairs = json.loads((root / files["pairs"]).read_text())
        _, messages = read_prediction_run(root / files["predictions"])
        stats = split_tables(pairs, messages, [f"{r}/{f}" for r, f in splits["video"]["test"]],
                             AffordancesLayout.ITERATION_ROWS, seed=SPLIT_SEEDS["video"])
        out[str(n)] = {"rows": {row: {"summary": t["summary"], "n_test": t["n_test"]}
                                for row, t in stats.tables["rows"].items()},
                       "segmentation": segmentation({"video": root / files["annotated"]}, splits["video"]["test"],
                                                    every, ("solv",))["solv"]}
    return out


def write_report(root: str | os.PathLike[str]) -> dict[str, Any]:
    """Computes the tables, writes `report.html` and `results.json`; returns the results."""
    from analysis.studies.affordances_html import figures, render_html

    root = Path(root)
    doc = compute(root)
    replace_files(root, {"results.json": json.dumps(json_safe(doc), indent=1) + "\n",
                         "report.html": render_html(doc, figures(root, doc))})
    return doc


def print_table(doc: dict[str, Any]) -> None:
    """Table 23 per split and the hypotheses' verdicts on the terminal."""
    console = Console(stderr=True)
    for split, tables in doc["splits"].items():
        table = Table(title=f"affordances, {split} split (tuned thresholds; mean ± std over heads, "
                            f"[95% over {tables['design']['episodes']} test episodes])")
        for col in ("row", "recall", "precision", "F1", "accuracy"):
            table.add_column(col)
        for row, r in tables["rows"].items():
            s = r["summary"]["tuned"]
            table.add_row(row, *(f"{s[k]['mean']:.3f} ± {s[k]['std']:.3f} [{s[k]['low']:.3f}, {s[k]['high']:.3f}]"
                                 for k in st.METRICS))
        console.print(table)
        sel = tables["selection"]
        chose = "; ".join(s["chose"] for s in sel["selections"])
        console.print(f"{split} test episodes: {sel['status']}" + (f" ({chose})" if chose else ""), markup=False)
    ablation = doc.get("iterations") or {}
    if ablation:
        table = Table(title="slot-iterations ablation, video split (tuned macro F1, mean over heads)")
        table.add_column("iterations")
        for row in AffordancesLayout.ITERATION_ROWS:
            table.add_column(row)
        for n in sorted(ablation, key=int):
            table.add_row(n, *(f"{ablation[n]['rows'][r]['summary']['tuned']['f1']['mean']:.3f}"
                               for r in AffordancesLayout.ITERATION_ROWS))
        console.print(table)
    print_hypotheses(doc.get("hypotheses"), console)
