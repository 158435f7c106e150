"""The declared design of an experiment and its observations as a tidy (long-format) table.

A `Design` names the random levels of an experiment, outermost first, drawn from `LEVELS`;
the first is the *top* level, at which every interval and test clusters or resamples. The
`unit` is the level one analysed value belongs to: observations below it (items of one
episode) are averaged into one value per unit first, so items of one episode are one
cluster's members and never independent. Labels nest: an episode is identified by its own
label together with its ancestors' labels, so episode indices may restart in every agent
seed.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from analysis.stats.errors import StatsError

LEVELS: tuple[str, ...] = (
    "scene_seed",
    "episode",
    "item",
    "agent_seed",
    "head_seed",
    "encoder_seed",
)
"""The random levels a design may declare (an item is a measurement within an episode)."""


@dataclasses.dataclass(frozen=True, kw_only=True)
class Design:
    """An experiment's random levels, its unit of analysis and what pairs two arms.

    Example: `Design(levels=("encoder_seed", "agent_seed", "episode"), unit="episode",
    paired_on="scene_seed")`: encoder seeds are the top clusters; each holds agent seeds,
    each of which plays episodes; two arms pair up by scene seed within an encoder seed.
    """

    levels: tuple[str, ...]
    """Random levels, outermost first, each one of `LEVELS`; `levels[0]` is the top level."""
    unit: str
    """The level of one analysed value, one of `levels`; finer observations are averaged."""
    paired_on: str | None = None
    """A label (a level, or another label such as "scene_seed") matching two arms'
    observations within each top cluster; None for unpaired designs."""

    def __post_init__(self) -> None:
        levels = tuple(self.levels)
        object.__setattr__(self, "levels", levels)
        if not levels:
            raise StatsError("Design.levels is empty; name at least the top level")
        for level in levels:
            if level not in LEVELS:
                raise StatsError(f"Design.levels: unknown level {level!r} (known: {LEVELS})")
        if len(set(levels)) != len(levels):
            raise StatsError(f"Design.levels repeats a level: {levels}")
        if (
            "item" in levels
            and "episode" in levels
            and levels.index("item") < levels.index("episode")
        ):
            raise StatsError(f"Design.levels: 'item' is within 'episode', not above it: {levels}")
        if self.unit not in levels:
            raise StatsError(f"Design.unit {self.unit!r} is not one of levels {levels}")
        if self.paired_on is not None and not self.paired_on:
            raise StatsError("Design.paired_on is an empty string; use None for unpaired")
        if self.paired_on in levels and levels.index(self.paired_on) > levels.index(self.unit):
            raise StatsError(
                f"Design.paired_on {self.paired_on!r} is finer than unit {self.unit!r}"
            )

    @property
    def top(self) -> str:
        """The top random level: intervals and tests cluster or resample here."""
        return self.levels[0]

    @property
    def unit_levels(self) -> tuple[str, ...]:
        """The levels from the top down to the unit, inclusive."""
        return self.levels[: self.levels.index(self.unit) + 1]


@dataclasses.dataclass(frozen=True, eq=False)
class Observations:
    """One metric's observations as a tidy table: a value per row and a label per level.

    Attributes:
        values: (N,) float values (a rate's rows are 0/1); NaN rows are dropped by every
            statistic.
        labels: Name -> (N,) int or str labels, one array per design level (at least the top
            level down to the unit) and any others, such as "scene_seed" for pairing.
        metric: The metric's name ("success", "reward").
    """

    values: np.ndarray
    labels: Mapping[str, np.ndarray]
    metric: str = "value"

    def __post_init__(self) -> None:
        values = np.asarray(self.values, dtype=np.float64)
        if values.ndim != 1:
            raise StatsError(f"Observations.values must be 1-D, got shape {values.shape}")
        labels: dict[str, np.ndarray] = {}
        for name, column in self.labels.items():
            arr = np.asarray(column)
            if arr.shape != values.shape:
                raise StatsError(
                    f"Observations label {name!r} has shape {arr.shape}, values {values.shape}"
                )
            labels[str(name)] = arr.astype(str) if arr.dtype == object else arr
        object.__setattr__(self, "values", values)
        object.__setattr__(self, "labels", labels)

    @classmethod
    def from_rows(
        cls, rows: Sequence[Mapping[str, Any]], *, value: str, labels: Sequence[str]
    ) -> Observations:
        """Observations from row dicts (a metrics document's episodes, a study's items).

        Args:
            rows: One dict per observation holding `value` and every name in `labels`; a
                bool value counts as 0/1 and a None value as NaN.
            value: The key of the value (it names the metric).
            labels: The keys of the label columns.

        Raises:
            StatsError: A row lacks a key.
        """
        for i, row in enumerate(rows):
            for key in (value, *labels):
                if key not in row:
                    raise StatsError(f"row {i} has no {key!r} (keys: {sorted(row)})")
        vals = np.array([np.nan if r[value] is None else float(r[value]) for r in rows], np.float64)
        cols = {k: np.array([r[k] for r in rows]) for k in labels}
        return cls(vals, cols, metric=value)

    def select(self, mask: np.ndarray) -> Observations:
        """The rows where the (N,) boolean `mask` holds (one arm, one task), same metric."""
        keep = np.asarray(mask, dtype=bool)
        if keep.shape != self.values.shape:
            raise StatsError(f"select: mask shape {keep.shape} against {self.values.shape} rows")
        return Observations(
            self.values[keep], {k: v[keep] for k, v in self.labels.items()}, self.metric
        )

    def __len__(self) -> int:
        return int(self.values.size)


@dataclasses.dataclass(frozen=True, eq=False)
class Units:
    """Observations averaged to one value per unit, with each unit's path of level codes.

    Attributes:
        values: (U,) the unit values.
        paths: (U, D) int codes of the unit's labels from the top level (column 0) down.
        clusters: (U,) the unit's top cluster, 0..G-1.
        top_labels: (G,) the top level's label of each cluster.
    """

    values: np.ndarray
    paths: np.ndarray
    clusters: np.ndarray
    top_labels: np.ndarray

    @property
    def n_clusters(self) -> int:
        """G, the number of top clusters holding at least one unit."""
        return int(self.top_labels.size)

    def cluster_sums(self) -> tuple[np.ndarray, np.ndarray]:
        """(G,) sums of the unit values per cluster and (G,) units per cluster."""
        g = self.n_clusters
        return (
            np.bincount(self.clusters, weights=self.values, minlength=g),
            np.bincount(self.clusters, minlength=g).astype(np.float64),
        )


def prefix_codes(columns: Sequence[np.ndarray]) -> np.ndarray:
    """(N, L) int codes of the rows' label tuples cut after each position.

    Column d numbers the distinct tuples (columns[0][i], ..., columns[d][i]) in sorted
    tuple order, so column d codes a level's nested path.

    Args:
        columns: L (N,) label arrays (int or str), outermost first.
    """
    n = int(columns[0].size) if columns else 0
    out = np.zeros((n, len(columns)), np.int64)
    if n == 0:
        return out
    code = np.zeros(n, np.int64)
    for d, column in enumerate(columns):
        inverse = np.unique(column, return_inverse=True)[1].reshape(-1)
        combined = code * (int(inverse.max()) + 1) + inverse  # lexicographic: (prefix, label)
        code = np.unique(combined, return_inverse=True)[1].reshape(-1).astype(np.int64)
        out[:, d] = code
    return out


def codes(columns: Sequence[np.ndarray]) -> np.ndarray:
    """(N,) int codes of the rows' label tuples, numbered in sorted tuple order.

    Args:
        columns: (N,) label arrays (int or str), one per position of the tuple.
    """
    full = prefix_codes(columns)
    return full[:, -1] if full.shape[1] else np.zeros(0, np.int64)


def require_labels(obs: Observations, names: Sequence[str]) -> None:
    """Raises StatsError naming the first of `names` that `obs` has no label for."""
    for name in names:
        if name not in obs.labels:
            raise StatsError(
                f"observations of {obs.metric!r} have no {name!r} labels (have {sorted(obs.labels)})"
            )


def to_units(obs: Observations, design: Design) -> Units:
    """The finite observations averaged to one value per unit of `design`.

    Raises:
        StatsError: A level from the top down to the unit has no labels.
    """
    levels = design.unit_levels
    require_labels(obs, levels)
    keep = np.isfinite(obs.values)
    values = obs.values[keep]
    columns = [obs.labels[name][keep] for name in levels]
    if values.size == 0:
        empty = np.zeros(0, np.int64)
        return Units(values, np.zeros((0, len(levels)), np.int64), empty, obs.labels[levels[0]][:0])
    path_codes = prefix_codes(columns)
    unit = path_codes[:, -1]
    n_units = int(unit.max()) + 1
    sums = np.bincount(unit, weights=values, minlength=n_units)
    counts = np.bincount(unit, minlength=n_units)
    first = np.zeros(n_units, np.int64)
    first[unit[::-1]] = np.arange(unit.size)[::-1]
    paths = path_codes[first]
    _, clusters = np.unique(paths[:, 0], return_inverse=True)
    clusters = clusters.reshape(-1).astype(np.int64)
    labels_first = columns[0][first]
    top_labels = np.empty(int(clusters.max()) + 1, dtype=labels_first.dtype)
    top_labels[clusters] = labels_first
    return Units(sums / counts, paths, clusters, top_labels)
