"""What an `act` episode holds: kinds, kind sets, appearance, rest poses, placement, action.

Pure numpy (no MuJoCo), so the scene distribution is tested on thousands of draws.

Every kind of the object library but pour's beads can be acted on. Appearance is randomised
so that it is no shortcut to the kind: colour (any hue, saturation 0.35-0.95, value
0.45-0.95), uniform scale 0.85-1.15, yaw, and position; 0-2 other objects of other kinds
stand beside the acted-on one. Bottles and cans lie on their side (rollable is about a
cylinder on its side); every other kind stands upright.

Splits (`TaskConfig.split` of `act`): "train" draws every kind; "kinds-a" and "kinds-b" only
those of KIND_SETS' set A or set B (the object-based split: a head trained on set A is
tested on the unseen kinds of set B). Each set holds every one of the five affordances.
"observe" draws the scene "train" draws from the same seed, but its action is "hover": the
tool passes over the acted-on object and touches nothing (episodes without object
interaction, what a binder is pretrained on before it is fine-tuned on action videos).
"""

from __future__ import annotations

import colorsys
import dataclasses
import math

import numpy as np

from pipelines.sim.objects import ObjectKind, get_kind

ACT_KINDS: tuple[str, ...] = (
    "cup", "bottle", "can", "cube", "ball", "sponge", "paper", "towel", "box", "mug", "glass", "bowl",
)
"""Kinds an episode can hold, in pool order."""
KIND_SETS: dict[str, tuple[str, ...]] = {
    "kinds-a": ("cup", "bottle", "cube", "ball", "sponge", "paper", "mug", "bowl"),
    "kinds-b": ("can", "towel", "box", "glass"),
}
"""The object-based split's kind sets (disjoint; together ACT_KINDS)."""
VESSELS: tuple[str, ...] = ("cup", "mug", "glass", "bowl")
"""Open vessels (inner radius, half height in `ObjectKind.size`); "box" is an open box."""
LYING: tuple[str, ...] = ("bottle", "can")
"""Cylinders that lie on their side."""
WALL = 0.004
"""Wall thickness of vessels and the open box at scale 1, metres."""
HANDLE = 0.022
SCALES = (0.85, 1.15)
SATURATION = (0.35, 0.95)
VALUE = (0.45, 0.95)
ACTIONS: tuple[str, ...] = ("push", "poke")
"""push: slide the tool through the object along a direction (it slides, or rolls on);
poke: lower the tool onto the object's centre (it stops on a rigid top, sinks into a soft
one, enters an open vessel)."""
HOVER = "hover"
"""The action of split "observe": the tool passes high over the acted-on object, touching nothing."""
OBSERVE = "observe"
TARGET_REGION = ((0.44, 0.58), (-0.10, 0.10))
"""x, y ranges of the acted-on object's centre, metres."""
REGION_X = (0.34, 0.68)
N_OTHERS = (0, 2)
OBJECT_GAP = 0.03
PUSH_LANE = 0.16
"""Table kept free ahead of a pushed object (it may roll on), metres."""
TRIES = 200


def kinds_of(split: str) -> tuple[str, ...]:
    """Kinds a split draws from."""
    return KIND_SETS.get(split, ACT_KINDS)


def half_height(kind: ObjectKind, scale: float = 1.0) -> float:
    """Height of the body origin above the table at rest (origin at the object's centre)."""
    if kind.name in VESSELS:
        return scale * (kind.size[1] + WALL)
    if kind.name in LYING or kind.shape == "sphere":
        return scale * kind.size[0]
    return scale * kind.size[-1]


def footprint(kind: ObjectKind, scale: float = 1.0) -> float:
    """Radius of the table disc the object covers at rest, metres."""
    if kind.name in VESSELS:
        return scale * (kind.size[0] + WALL + (HANDLE if kind.shape == "mug" else 0.0))
    if kind.name in LYING:
        return scale * math.hypot(kind.size[0], kind.size[1])
    if kind.shape == "box":
        return scale * math.hypot(kind.size[0], kind.size[1])
    return scale * kind.size[0]


def rest_quat(kind: ObjectKind, yaw: float) -> tuple[float, float, float, float]:
    """(w, x, y, z) of the object at rest with heading `yaw`: a yaw, after a quarter turn
    about x for the lying cylinders (their axis then lies along the yawed y axis)."""
    cz, sz = math.cos(yaw / 2), math.sin(yaw / 2)
    if kind.name not in LYING:
        return (cz, 0.0, 0.0, sz)
    cx = sx = math.sqrt(0.5)
    return (cz * cx, cz * sx, sz * sx, sz * cx)


@dataclasses.dataclass(frozen=True)
class Placement:
    """One object placed for an episode.

    Attributes:
        name: Pool body name ("obj_<kind>").
        kind: Kind name.
        rgba: Colour.
        scale: Uniform scale.
        xy: Centre on the table, metres.
        yaw: Heading, rad.
    """

    name: str
    kind: str
    rgba: tuple[float, float, float, float]
    scale: float
    xy: tuple[float, float]
    yaw: float

    def as_fact(self) -> dict[str, object]:
        kind = get_kind(self.kind)
        return {"name": self.name, "kind": self.kind, "kind_id": kind.kind_id,
                "affordances": list(kind.affordances), "rgba": list(self.rgba),
                "scale": self.scale, "xy": list(self.xy), "yaw": self.yaw}


@dataclasses.dataclass(frozen=True)
class Layout:
    """An episode's scene: the acted-on object, the others, and the action.

    Attributes:
        target: The acted-on object.
        others: The other objects (0-2).
        action: One of ACTIONS.
        direction: Push heading in the table plane, rad (also drawn for pokes).
    """

    target: Placement
    others: tuple[Placement, ...]
    action: str
    direction: float


def body_name(kind: str) -> str:
    return f"obj_{kind}"


def actions_for(kind: str) -> tuple[str, ...]:
    """Actions that can act on `kind`: a paper sheet is too thin to push."""
    return ("poke",) if kind == "paper" else ACTIONS


def _colour(rng: np.random.Generator) -> tuple[float, float, float, float]:
    r, g, b = colorsys.hsv_to_rgb(rng.uniform(), rng.uniform(*SATURATION), rng.uniform(*VALUE))
    return (float(r), float(g), float(b), 1.0)


def in_view(xy: np.ndarray, radius: float) -> bool:
    """Inside REGION_X and the `close` camera's view (|y| <= 0.30 - 0.28 (x - 0.2))."""
    x, y = float(xy[0]), float(xy[1])
    return REGION_X[0] <= x <= REGION_X[1] and abs(y) + radius <= 0.30 - 0.28 * (x - 0.2)


def sample_layout(rng: np.random.Generator, split: str) -> Layout:
    """Draws one episode's scene from the split's kinds (the only randomness is `rng`)."""
    kinds = kinds_of(split)
    order = [kinds[int(i)] for i in rng.permutation(len(kinds))]
    n_others = int(rng.integers(N_OTHERS[0], N_OTHERS[1] + 1))
    target_kind = order[0]
    options = actions_for(target_kind)
    action = options[int(rng.integers(len(options)))]
    direction = float(rng.uniform(-math.pi, math.pi))
    scale = float(rng.uniform(*SCALES))
    (x0, x1), (y0, y1) = TARGET_REGION
    xy = (float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1)))
    target = Placement(body_name(target_kind), target_kind, _colour(rng), scale, xy,
                       float(rng.uniform(-math.pi, math.pi)))
    heading = np.array([math.cos(direction), math.sin(direction)])
    placed = [target]
    for kind_name in order[1 : 1 + n_others]:
        kind = get_kind(kind_name)
        scale = float(rng.uniform(*SCALES))
        rgba, yaw = _colour(rng), float(rng.uniform(-math.pi, math.pi))
        radius = footprint(kind, scale)
        for _ in range(TRIES):
            spot = np.array([rng.uniform(*REGION_X), rng.uniform(-0.30, 0.30)])
            if not in_view(spot, radius):
                continue
            if any(np.linalg.norm(spot - np.array(p.xy)) < radius + footprint(get_kind(p.kind), p.scale) + OBJECT_GAP
                   for p in placed):
                continue
            ahead = spot - np.array(target.xy)
            along = float(ahead @ heading)
            side = float(ahead @ np.array([-heading[1], heading[0]]))
            if action == "push" and 0 < along < PUSH_LANE + radius and abs(side) < radius + 0.08:
                continue
            placed.append(Placement(body_name(kind_name), kind_name, rgba, scale,
                                    (float(spot[0]), float(spot[1])), yaw))
            break
    # "observe" consumes the draws "train" does (same seed, same scene), then hovers instead.
    return Layout(target, tuple(placed[1:]), HOVER if split == OBSERVE else action, direction)


__all__ = ["ACT_KINDS", "ACTIONS", "HOVER", "OBSERVE", "KIND_SETS", "Layout", "Placement", "sample_layout"]
