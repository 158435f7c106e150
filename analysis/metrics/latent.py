"""VAE figures (study B): reconstruction BCE, KL (total and per dimension), latent statistics.

Pure functions. The KL is that of a diagonal Gaussian posterior against N(0, I), per
dimension `0.5 * (mean^2 + exp(logvar) - 1 - logvar)`, as in the training loss (beta = 1).
Decisions:

* A latent with any non-finite value in `mean` or `logvar` is **excluded** from every
  statistic and counted in `n_nonfinite`; it is never averaged in as NaN or 0.
* A dimension is *active* when the variance of its posterior mean across samples exceeds
  `ACTIVE_VARIANCE` (Burda et al.'s activity criterion); per-dimension mean KL is reported
  beside it.
* BCE is summed over pixels (the study's `binary_crossentropy x 76,800` form) with
  predictions clipped to [1e-7, 1 - 1e-7]; `bce_per_pixel` is the same divided by pixels.
"""

from __future__ import annotations

from typing import Any

import numpy as np

ACTIVE_VARIANCE = 0.01
_EPS = 1e-7


def kl_per_dim(mean: np.ndarray, logvar: np.ndarray) -> np.ndarray:
    """KL(N(mean, exp(logvar)) || N(0, 1)) per dimension; same shape as `mean`."""
    mean = np.asarray(mean, dtype=np.float64)
    logvar = np.asarray(logvar, dtype=np.float64)
    if mean.shape != logvar.shape:
        raise ValueError(f"mean and logvar shapes differ: {mean.shape} vs {logvar.shape}")
    return 0.5 * (mean**2 + np.exp(logvar) - 1.0 - logvar)


def bce_sum(target: np.ndarray, prediction: np.ndarray) -> float:
    """Binary cross-entropy summed over all elements.

    Args:
        target: Values in [0, 1] (e.g. a 0/1 foreground mask).
        prediction: Same shape, probabilities in [0, 1].

    Returns:
        The sum; NaN if the arrays are empty.
    """
    t = np.asarray(target, dtype=np.float64)
    p = np.clip(np.asarray(prediction, dtype=np.float64), _EPS, 1.0 - _EPS)
    if t.shape != p.shape:
        raise ValueError(f"target and prediction shapes differ: {t.shape} vs {p.shape}")
    if t.size == 0:
        return float("nan")
    return float(-np.sum(t * np.log(p) + (1.0 - t) * np.log(1.0 - p)))


def latent_statistics(means: np.ndarray, logvars: np.ndarray) -> dict[str, Any]:
    """Statistics of a set of latents of one model.

    Args:
        means: (N, L) posterior means.
        logvars: (N, L) posterior log-variances.

    Returns:
        `n` (finite latents used), `n_nonfinite` (excluded), `dim`, `kl_mean` (mean total
        KL per latent), `kl_per_dim` (L,), `mean_mean` (L,), `mean_std` (L,),
        `active_dims` (count) and `active` (L,) booleans. With no finite latent every
        figure is NaN and the counts 0.
    """
    means = np.asarray(means, dtype=np.float64)
    logvars = np.asarray(logvars, dtype=np.float64)
    if means.ndim != 2 or means.shape != logvars.shape:
        raise ValueError(
            f"means and logvars must both be (N, L), got {means.shape}, {logvars.shape}"
        )
    finite = np.all(np.isfinite(means), axis=1) & np.all(np.isfinite(logvars), axis=1)
    m, lv = means[finite], logvars[finite]
    dim = means.shape[1]
    nan = [float("nan")] * dim
    if m.shape[0] == 0:
        return {
            "n": 0,
            "n_nonfinite": int(np.count_nonzero(~finite)),
            "dim": dim,
            "kl_mean": float("nan"),
            "kl_per_dim": nan,
            "mean_mean": nan,
            "mean_std": nan,
            "active_dims": 0,
            "active": [False] * dim,
        }
    kl = kl_per_dim(m, lv)
    variance = m.var(axis=0)
    active = variance > ACTIVE_VARIANCE
    return {
        "n": int(m.shape[0]),
        "n_nonfinite": int(np.count_nonzero(~finite)),
        "dim": dim,
        "kl_mean": float(kl.sum(axis=1).mean()),
        "kl_per_dim": kl.mean(axis=0).tolist(),
        "mean_mean": m.mean(axis=0).tolist(),
        "mean_std": np.sqrt(variance).tolist(),
        "active_dims": int(np.count_nonzero(active)),
        "active": active.tolist(),
    }
