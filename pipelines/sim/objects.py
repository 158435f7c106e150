"""The object library: every kind of object a scene can hold, with its affordances.

Affordance 5-vectors follow `recorder.records.AFFORDANCES`: foldable, rollable,
squeezable, containment, tearable. Kind ids are stable: never renumber, only append.
Shapes are MuJoCo primitives (half-sizes in metres) so that scenes build without meshes.
"""

from __future__ import annotations

import dataclasses

from pipelines.sim.errors import ConfigError


@dataclasses.dataclass(frozen=True)
class ObjectKind:
    """One kind of object.

    Attributes:
        kind_id: Stable integer id (never reused).
        name: Kind name, e.g. "cup".
        affordances: 0/1 per affordance, in AFFORDANCES order.
        rgba: Default colour.
        shape: MuJoCo geom type of its main geom ("box", "cylinder", "sphere"), or "cup" /
            "mug" (an open vessel built from walls, a mug with a handle).
        size: MuJoCo geom size (half-sizes / radius, half-height), metres; for vessels the
            inner radius and half height of a nominal one.
        mass: Mass in kg.
    """

    kind_id: int
    name: str
    affordances: tuple[int, int, int, int, int]
    rgba: tuple[float, float, float, float]
    shape: str
    size: tuple[float, ...]
    mass: float


_KINDS: tuple[ObjectKind, ...] = (
    # A cup holds things; it is rigid, it does not roll (on its base), fold or tear.
    ObjectKind(1, "cup", (0, 0, 0, 1, 0), (0.85, 0.33, 0.10, 1.0), "cup", (0.032, 0.045), 0.10),
    # A (plastic) bottle rolls on its side, can be squeezed and holds liquid.
    ObjectKind(
        2, "bottle", (0, 1, 1, 1, 0), (0.20, 0.55, 0.85, 1.0), "cylinder", (0.035, 0.055), 0.25
    ),
    # A (metal) can rolls and holds; squeezing a full can is not an everyday action.
    ObjectKind(3, "can", (0, 1, 0, 1, 0), (0.80, 0.80, 0.82, 1.0), "cylinder", (0.033, 0.05), 0.20),
    # A solid wooden cube: no affordance of the five.
    ObjectKind(
        4, "cube", (0, 0, 0, 0, 0), (0.90, 0.75, 0.15, 1.0), "box", (0.025, 0.025, 0.025), 0.15
    ),
    # A rubber ball rolls and squeezes.
    ObjectKind(5, "ball", (0, 1, 1, 0, 0), (0.85, 0.15, 0.20, 1.0), "sphere", (0.035,), 0.06),
    # A kitchen sponge squeezes and can be torn.
    ObjectKind(
        6, "sponge", (0, 0, 1, 0, 1), (0.95, 0.90, 0.30, 1.0), "box", (0.045, 0.03, 0.015), 0.02
    ),
    # A paper sheet folds, rolls up and tears.
    ObjectKind(
        7, "paper", (1, 1, 0, 0, 1), (0.97, 0.97, 0.95, 1.0), "box", (0.10, 0.07, 0.002), 0.01
    ),
    # A towel folds, rolls up and squeezes (wringing).
    ObjectKind(
        8, "towel", (1, 1, 1, 0, 0), (0.35, 0.75, 0.55, 1.0), "box", (0.12, 0.08, 0.006), 0.08
    ),
    # A cardboard box folds flat, squeezes, holds things and tears.
    ObjectKind(
        9, "box", (1, 0, 1, 1, 1), (0.65, 0.48, 0.30, 1.0), "box", (0.06, 0.045, 0.04), 0.10
    ),
    # The pour task's beads: small rigid spheres that roll.
    ObjectKind(10, "sphere", (0, 1, 0, 0, 0), (0.15, 0.65, 0.25, 1.0), "sphere", (0.009,), 0.005),
    # Cup-like vessels of `pour-hard` (size: inner radius, half height). A ceramic mug with a
    # handle, a drinking glass and a bowl hold things; rigid, none rolls on its base.
    ObjectKind(11, "mug", (0, 0, 0, 1, 0), (0.90, 0.90, 0.86, 1.0), "mug", (0.045, 0.040), 0.30),
    ObjectKind(12, "glass", (0, 0, 0, 1, 0), (0.75, 0.85, 0.90, 1.0), "cup", (0.040, 0.050), 0.20),
    ObjectKind(13, "bowl", (0, 0, 0, 1, 0), (0.80, 0.30, 0.25, 1.0), "cup", (0.065, 0.028), 0.25),
)

KINDS: dict[str, ObjectKind] = {kind.name: kind for kind in _KINDS}
"""Every object kind by name."""

KINDS_BY_ID: dict[int, ObjectKind] = {kind.kind_id: kind for kind in _KINDS}
"""Every object kind by its stable id."""


def get_kind(name: str) -> ObjectKind:
    """Returns the kind called `name`.

    Raises:
        ConfigError: If no kind has that name.
    """
    try:
        return KINDS[name]
    except KeyError:
        known = ", ".join(sorted(KINDS))
        raise ConfigError(f"unknown object kind {name!r} (known: {known})") from None


# Push objects stay under ~11 cm tall: the Panda's palm is ~10 cm above its fingertips, so
# a taller object is hit high by the hand while the fingers push low, and tips over.
