"""Multi-label affordance scores (study A, A1): macro recall, precision, F1 and accuracy.

Pure functions over (N, 5) arrays in `recorder.records.AFFORDANCES` order. Decisions:

* A prediction is positive when its probability is **>= the label's threshold**
  (0.5 unless thresholds are tuned).
* Per label: precision = TP / (TP + FP), recall = TP / (TP + FN), F1 = 2TP / (2TP + FP + FN),
  accuracy = (TP + TN) / N. A ratio whose denominator is 0 is NaN (undefined), as
  scikit-learn's `zero_division=np.nan`; e.g. a label no object has and no slot predicts.
* Macro figures are the mean over the labels where the figure is defined (NaN ignored);
  macro accuracy is the mean of the per-label accuracies (not exact-match accuracy, which
  is reported separately as `subset_accuracy`).
* Zero rows: every figure is NaN and every count 0.
"""

from __future__ import annotations

from typing import Any

import numpy as np

DEFAULT_THRESHOLD = 0.5
THRESHOLD_GRID: tuple[float, ...] = tuple(round(x, 2) for x in np.arange(0.05, 1.0, 0.05))
"""Candidate thresholds `tune_thresholds` tries (0.05 ... 0.95)."""


def _check(y_true: np.ndarray, y_prob: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(y_true)
    p = np.asarray(y_prob, dtype=np.float64)
    if t.ndim != 2 or p.shape != t.shape:
        raise ValueError(f"y_true and y_prob must both be (N, L), got {t.shape} and {p.shape}")
    return t.astype(bool), p


def _div(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a = a.astype(np.float64)
    b = b.astype(np.float64)
    out = np.full(a.shape, np.nan)
    np.divide(a, b, out=out, where=b > 0)
    return out


def confusion_counts(y_true: np.ndarray, y_pred: np.ndarray) -> np.ndarray:
    """Per-label binary confusion matrices.

    Args:
        y_true: (N, L) 0/1 targets.
        y_pred: (N, L) 0/1 decisions.

    Returns:
        (L, 2, 2) int64, `[label][true][pred]`: [[TN, FP], [FN, TP]] (scikit-learn's
        `multilabel_confusion_matrix` layout).
    """
    t = np.asarray(y_true).astype(bool)
    p = np.asarray(y_pred).astype(bool)
    out = np.zeros((t.shape[1], 2, 2), np.int64)
    out[:, 0, 0] = np.sum(~t & ~p, axis=0)
    out[:, 0, 1] = np.sum(~t & p, axis=0)
    out[:, 1, 0] = np.sum(t & ~p, axis=0)
    out[:, 1, 1] = np.sum(t & p, axis=0)
    return out


def multilabel_scores(
    y_true: np.ndarray, y_prob: np.ndarray, *, thresholds: np.ndarray | None = None
) -> dict[str, Any]:
    """Macro and per-label scores of multi-label probabilities.

    Args:
        y_true: (N, L) 0/1 targets.
        y_prob: (N, L) probabilities.
        thresholds: (L,) decision thresholds; 0.5 each when None.

    Returns:
        `macro_precision`, `macro_recall`, `macro_f1`, `macro_accuracy`, `subset_accuracy`,
        per-label lists `precision`, `recall`, `f1`, `accuracy`, `support` (positives),
        `confusion` ((L, 2, 2) as nested lists), `thresholds` and `n`.
    """
    t, p = _check(y_true, y_prob)
    n, labels = t.shape
    th = np.full(labels, DEFAULT_THRESHOLD) if thresholds is None else np.asarray(thresholds)
    if th.shape != (labels,):
        raise ValueError(f"thresholds must be ({labels},), got {th.shape}")
    pred = p >= th[None, :]
    cm = confusion_counts(t, pred)
    tn, fp, fn, tp = cm[:, 0, 0], cm[:, 0, 1], cm[:, 1, 0], cm[:, 1, 1]
    precision = _div(tp, tp + fp)
    recall = _div(tp, tp + fn)
    f1 = _div(2 * tp, 2 * tp + fp + fn)
    accuracy = _div(tp + tn, np.full(labels, n))
    return {
        "n": int(n),
        "macro_precision": _nanmean(precision),
        "macro_recall": _nanmean(recall),
        "macro_f1": _nanmean(f1),
        "macro_accuracy": _nanmean(accuracy),
        "subset_accuracy": float(np.mean(np.all(pred == t, axis=1))) if n else float("nan"),
        "precision": precision.tolist(),
        "recall": recall.tolist(),
        "f1": f1.tolist(),
        "accuracy": accuracy.tolist(),
        "support": (tp + fn).tolist(),
        "confusion": cm.tolist(),
        "thresholds": th.astype(float).tolist(),
    }


def _nanmean(x: np.ndarray) -> float:
    x = np.asarray(x, dtype=np.float64)
    return float(np.mean(x[~np.isnan(x)])) if np.any(~np.isnan(x)) else float("nan")


def tune_thresholds(
    y_true: np.ndarray, y_prob: np.ndarray, *, grid: tuple[float, ...] = THRESHOLD_GRID
) -> np.ndarray:
    """Per-label thresholds that maximise F1 on a validation split (study A's procedure).

    Ties go to the candidate closest to 0.5; a label whose F1 is undefined at every
    candidate (no positives, none predicted) keeps 0.5.

    Args:
        y_true: (N, L) validation targets.
        y_prob: (N, L) validation probabilities.
        grid: Candidate thresholds.

    Returns:
        (L,) float64 thresholds.
    """
    t, p = _check(y_true, y_prob)
    out = np.full(t.shape[1], DEFAULT_THRESHOLD)
    order = sorted(grid, key=lambda g: abs(g - DEFAULT_THRESHOLD))
    for k in range(t.shape[1]):
        best = -1.0
        for g in order:
            pred = p[:, k] >= g
            tp = np.sum(pred & t[:, k])
            denom = 2 * tp + np.sum(pred & ~t[:, k]) + np.sum(~pred & t[:, k])
            if denom == 0:
                continue
            f1 = 2 * tp / denom
            if f1 > best:
                best, out[k] = f1, g
    return out
