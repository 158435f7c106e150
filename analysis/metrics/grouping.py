"""Which true instances count as one object when scoring segmentation.

The pour task's 12 spheres are separate instances in the true segmentation, but a few
slots cannot (and are not meant to) give each 2-pixel bead its own slot: scoring groups
every instance of a "grouped" kind into one label (the smallest of their ids). Every
other id is kept as it is.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

GROUPED_KINDS: tuple[str, ...] = ("sphere",)
"""Object kinds whose instances are scored as one object."""


def grouping_table(objects: Iterable[tuple[int, str]], *, kinds: tuple[str, ...] = GROUPED_KINDS) -> dict[int, int]:
    """Maps instance id -> scoring id, from (instance_id, kind) pairs."""
    table: dict[int, int] = {}
    first: dict[str, int] = {}
    for instance_id, kind in sorted(objects):
        if kind in kinds:
            first.setdefault(kind, instance_id)
            table[instance_id] = first[kind]
    return table


def group_ids(true_ids: np.ndarray, table: dict[int, int]) -> np.ndarray:
    """Returns `true_ids` (any shape) with every id in `table` replaced by its scoring id."""
    if not table:
        return np.asarray(true_ids)
    ids = np.asarray(true_ids)
    lut = np.arange(max(int(ids.max(initial=0)), max(table)) + 1, dtype=ids.dtype)
    for src, dst in table.items():
        lut[src] = dst
    return lut[ids]


def object_counts(kinds: Iterable[str], *, grouped: tuple[str, ...] = GROUPED_KINDS) -> dict[str, int]:
    """How many objects an episode has, counted the way its task config counts them.

    Instances of a grouped kind are not objects of their own (pour has 2 cups, and its 12
    spheres are the cup's content): they are counted apart, as `n_<kind>s`.

    Args:
        kinds: The kind of every object instance (`ObjectInfo.kind`).
        grouped: Kinds counted apart.

    Returns:
        `n_objects` and one `n_<kind>s` per grouped kind (0 when absent), e.g. pour:
        {"n_objects": 2, "n_spheres": 12}.
    """
    kinds = list(kinds)
    counts = {"n_objects": sum(k not in grouped for k in kinds)}
    for kind in grouped:
        counts[f"n_{kind}s"] = sum(k == kind for k in kinds)
    return counts
