"""What stands on the table in `pour-hard`: vessel kinds, colour bands, splits, placement.

Pure numpy (no MuJoCo), so the scene distribution is tested on thousands of draws.

The target is recognisable by two cues together: it is cup-like (a cup, mug or glass) AND
its colour is in the blue target band. Distractors defeat either cue alone: cup-like
lookalikes wear distractor colours, and "colour twins" (other kinds) wear target colours.

Splits (`TaskConfig.split`): "train" never uses the reserved hue bands nor the reserved
kind. "ood-colour" draws every colour (target, lookalikes, twins, the rest) from reserved
bands: the target from an unseen shade of blue, hue [0.61, 0.65), the distractors from
purples, hue [0.77, 0.90). "ood-kind" keeps train colours and puts a bowl, a cup-like kind
never used in train, among the distractors of every scene. "ood" does both. A colour split
draws as many numbers as the split it recolours, so "ood-colour" (or "ood") with seed s is
the "train" (or "ood-kind") scene of seed s in other colours: a paired comparison.
"""

from __future__ import annotations

import colorsys
import dataclasses

import numpy as np

from pipelines.sim.objects import ObjectKind, get_kind

TARGET_KINDS: tuple[str, ...] = ("cup", "mug", "glass")
"""Cup-like kinds the target is drawn from (every split)."""
LOOKALIKE_KINDS: tuple[str, ...] = TARGET_KINDS
"""Cup-like distractor kinds of the train distribution."""
SOLID_KINDS: tuple[str, ...] = ("can", "bottle", "cube", "ball", "sponge")
"""Other distractor kinds of the train distribution."""
OOD_KIND = "bowl"
"""The distractor kind reserved for the "ood-kind" and "ood" splits."""
VESSEL_DIMS: dict[str, tuple[float, float]] = {
    "cup": (0.050, 0.035),  # pour's target cup
    "mug": get_kind("mug").size[:2],  # type: ignore[dict-item]
    "glass": get_kind("glass").size[:2],  # type: ignore[dict-item]
    "bowl": get_kind("bowl").size[:2],  # type: ignore[dict-item]
}
"""Inner radius and half height of a vessel of scale 1, metres."""
WALL = 0.004
"""Wall thickness of a vessel of scale 1, metres."""
HANDLE = 0.022
"""How far a mug's handle sticks out of its wall at scale 1, metres."""
SCALES = (0.9, 1.1)
"""Range of the uniform scale of every vessel (target and lookalikes)."""
N_DISTRACTORS = (1, 3)

TARGET_HUES: dict[str, tuple[tuple[float, float], ...]] = {
    "train": ((0.55, 0.61), (0.65, 0.71)),
    "ood": ((0.61, 0.65),),
}
"""Hue bands (HSV, [0, 1)) of the target's colour; "ood" is reserved for the ood splits."""
DISTRACTOR_HUES: dict[str, tuple[tuple[float, float], ...]] = {
    "train": ((0.0, 0.42), (0.90, 1.0)),
    "ood": ((0.77, 0.90),),
}
"""Hue bands of distractor colours; hues [0.42, 0.55) and [0.71, 0.77) are never used, so a
lookalike's colour stays apart from the target's."""
SATURATION = (0.55, 0.90)
VALUE = (0.60, 0.90)
TWIN_PROBABILITY = 0.5
"""Chance that a distractor of a solid kind wears a target colour."""

REGION_X = (0.34, 0.68)
"""x range of distractor centres, metres; y is bounded by the `close` camera's view."""
TARGET_GAP = 0.05
"""Free table between a distractor and the target cup (the tilted held cup swings there)."""
OBJECT_GAP = 0.02
PATH_CLEARANCE = 0.05
"""Free table between a distractor and the held cup's straight path to the target."""
TRIES = 200


def colour_split(split: str) -> str:
    """Which colour bands a split draws from: "train" or "ood"."""
    return "ood" if split in ("ood", "ood-colour") else "train"


def kind_is_ood(split: str) -> bool:
    """Whether a split puts the reserved kind among the distractors."""
    return split in ("ood", "ood-kind")


@dataclasses.dataclass(frozen=True)
class Placement:
    """One object of the pool placed for an episode.

    Attributes:
        name: Body name ("target_<kind>" or "distractor_<kind>").
        kind: Kind name in the object library.
        role: "target", "lookalike" (cup-like, distractor colour), "twin" (other kind,
            target colour) or "other".
        rgba: Colour.
        hue: Its HSV hue in [0, 1).
        scale: Uniform scale (vessels; 1 for solid kinds).
        xy: Centre on the table, metres.
    """

    name: str
    kind: str
    role: str
    rgba: tuple[float, float, float, float]
    hue: float
    scale: float
    xy: tuple[float, float]

    @property
    def footprint(self) -> float:
        """Radius of the disc it covers on the table, metres."""
        return footprint(get_kind(self.kind), self.scale)

    def as_fact(self) -> dict[str, object]:
        """JSON-serialisable description."""
        return {"name": self.name, "kind": self.kind, "kind_id": get_kind(self.kind).kind_id,
                "role": self.role, "rgba": list(self.rgba), "hue": self.hue,
                "scale": self.scale, "xy": list(self.xy)}


def is_vessel(kind: ObjectKind) -> bool:
    return kind.shape in ("cup", "mug")


def footprint(kind: ObjectKind, scale: float = 1.0) -> float:
    """Radius of the table disc an upright object of `kind` covers, metres."""
    if is_vessel(kind):
        radius = VESSEL_DIMS[kind.name][0] + WALL + (HANDLE if kind.shape == "mug" else 0.0)
        return radius * scale
    if kind.shape == "box":
        return float(np.hypot(*kind.size[:2]))
    return float(kind.size[0])


def pool() -> tuple[tuple[str, str], ...]:
    """(body name, kind) of every object a pour-hard scene holds, placed or parked."""
    targets = tuple((f"target_{k}", k) for k in TARGET_KINDS)
    distractors = tuple(
        (f"distractor_{k}", k) for k in (*LOOKALIKE_KINDS, OOD_KIND, *SOLID_KINDS)
    )
    return targets + distractors


def _hue(rng: np.random.Generator, bands: tuple[tuple[float, float], ...]) -> float:
    lengths = np.array([b - a for a, b in bands])
    u = rng.uniform(0.0, float(lengths.sum()))
    for (a, _), length in zip(bands, lengths, strict=True):
        if u < length:
            return float(a + u)
        u -= length
    return float(bands[-1][1] - 1e-6)


def _colour(rng: np.random.Generator, bands: tuple[tuple[float, float], ...]) -> tuple[float, tuple[float, float, float, float]]:
    hue = _hue(rng, bands)
    r, g, b = colorsys.hsv_to_rgb(hue, rng.uniform(*SATURATION), rng.uniform(*VALUE))
    return hue, (float(r), float(g), float(b), 1.0)


def _in_view(xy: np.ndarray, radius: float) -> bool:
    """Inside REGION_X and the `close` camera's view (|y| <= 0.30 - 0.28 (x - 0.2))."""
    x, y = float(xy[0]), float(xy[1])
    return REGION_X[0] <= x <= REGION_X[1] and abs(y) + radius <= 0.30 - 0.28 * (x - 0.2)


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    t = float(np.clip(np.dot(p - a, ab) / max(float(np.dot(ab, ab)), 1e-12), 0.0, 1.0))
    return float(np.linalg.norm(p - (a + t * ab)))


def sample_layout(
    rng: np.random.Generator, split: str, target_xy: np.ndarray, start_xy: np.ndarray
) -> tuple[Placement, tuple[Placement, ...]]:
    """Draws the target vessel and 1-3 distractors of one episode.

    The first distractor is a lookalike (a bowl in the ood-kind splits); the others are
    drawn without repeating a kind. Each is placed clear of the target, of the others and,
    where the table allows, of the held cup's path from `start_xy` to `target_xy`; one
    that finds no spot in TRIES draws either way is left out.

    Args:
        rng: The episode's generator (the only source of randomness).
        split: One of `pipelines.sim.config.SPLITS`.
        target_xy: (2,) target centre.
        start_xy: (2,) the held cup's start.

    Returns:
        The target's placement and the distractors' (1 to 3).
    """
    colours = colour_split(split)
    target_kind = TARGET_KINDS[int(rng.integers(len(TARGET_KINDS)))]
    hue, rgba = _colour(rng, TARGET_HUES[colours])
    target = Placement(f"target_{target_kind}", target_kind, "target", rgba, hue,
                       float(rng.uniform(*SCALES)), (float(target_xy[0]), float(target_xy[1])))
    n = int(rng.integers(N_DISTRACTORS[0], N_DISTRACTORS[1] + 1))
    if kind_is_ood(split):
        kinds = [OOD_KIND]
        rest = [*LOOKALIKE_KINDS, *SOLID_KINDS]
    else:
        first = LOOKALIKE_KINDS[int(rng.integers(len(LOOKALIKE_KINDS)))]
        kinds = [first]
        rest = [k for k in (*LOOKALIKE_KINDS, *SOLID_KINDS) if k != first]
    picks = rng.permutation(len(rest))[: n - 1]
    kinds += [rest[int(i)] for i in picks]

    placed: list[Placement] = []
    target_pos = np.asarray(target_xy, float)
    start = np.asarray(start_xy, float)
    for kind_name in kinds:
        kind = get_kind(kind_name)
        if is_vessel(kind):
            role, bands, scale = "lookalike", DISTRACTOR_HUES[colours], float(rng.uniform(*SCALES))
        elif rng.uniform() < TWIN_PROBABILITY:
            role, bands, scale = "twin", TARGET_HUES[colours], 1.0
        else:
            role, bands, scale = "other", DISTRACTOR_HUES[colours], 1.0
        hue, rgba = _colour(rng, bands)
        radius = footprint(kind, scale)
        spot = None
        for attempt in range(2 * TRIES):
            xy = np.array([rng.uniform(*REGION_X), rng.uniform(-0.30, 0.30)])
            if not _in_view(xy, radius):
                continue
            if np.linalg.norm(xy - target_pos) < radius + target.footprint + TARGET_GAP:
                continue
            if any(np.linalg.norm(xy - np.array(p.xy)) < radius + p.footprint + OBJECT_GAP
                   for p in placed):
                continue
            if attempt < TRIES and _segment_distance(xy, start, target_pos) < radius + PATH_CLEARANCE:
                continue
            spot = xy
            break
        if spot is not None:
            placed.append(Placement(f"distractor_{kind_name}", kind_name, role, rgba, hue, scale,
                                    (float(spot[0]), float(spot[1]))))
    return target, tuple(placed)
