"""Study A's Algorithm-3 pairs, read from annotated `act` recordings.

Per recorded frame of an episode (every `every`-th step), the slot claiming most of the
acted-on object's true pixels (`task_facts.target_instance_id`) is a positive item with the
object's affordance 5-vector; one random slot claiming no object (the argmax slot of no
object's pixels) is a negative item with zeros. A frame where the acted-on object shows
fewer than MIN_PIXELS pixels gives no item. Slots are chosen on a mask family's masks:
"solv" (the spatial binder's, `/perception/slots`, shared by SOLV's variants and the
random-CNN features) or "supervised" (the mask-supervised model's own masks, the slot
variant "supervised"). Items carry the slot index; a row's vector is that slot of its topic.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from analysis.replay import Episode, open_episode

MIN_PIXELS = 8
FAMILIES: dict[str, str | None] = {"solv": None, "supervised": "supervised"}
"""Mask family -> the slot variant whose masks choose the slots (None: the spatial slots)."""
ROW_VARIANTS: dict[str, str | None] = {"spatial": None, "temporal": "temporal", "oace": "oace",
                                       "random_cnn": "random_cnn", "supervised": "supervised"}
"""Table row -> the slot topic its vectors are read from."""
ROW_FAMILY: dict[str, str] = {"spatial": "solv", "temporal": "solv", "oace": "solv", "random_cnn": "solv",
                              "supervised": "supervised"}


def frame_items(ep: Episode, camera: str, step: int, family: str, rng: np.random.Generator) -> list[dict[str, Any]]:
    """The (at most two) items of one frame for one mask family."""
    facts = ep.info.config.get("task_facts", {})
    target = int(facts["target_instance_id"])
    objects = {o.instance_id: o for o in ep.info.objects}
    seg = ep.frame(camera, step=step).segmentation
    slots = ep.slots(step=step, variant=FAMILIES[family])
    if seg is None or slots is None or target not in objects:
        return []
    hard = np.asarray(slots.masks).argmax(axis=0)
    if hard.shape != seg.shape:
        raise ValueError(f"{ep.path}: {family} masks {hard.shape} against segmentation {seg.shape}")
    k = len(slots.slots)
    if int((seg == target).sum()) < MIN_PIXELS:
        return []
    claimed = {int(np.bincount(hard[seg == obj], minlength=k).argmax()) for obj in objects if (seg == obj).any()}
    positive = int(np.bincount(hard[seg == target], minlength=k).argmax())
    base = {"episode": ep.path.name, "step": int(step), "kind": objects[target].kind}
    items = [{**base, "slot": positive, "target": [int(a) for a in objects[target].affordances]}]
    free = [s for s in range(k) if s not in claimed]
    if free:
        items.append({**base, "slot": int(rng.choice(free)), "target": [0] * 5, "kind": ""})
    return items


def episode_items(path: Path, camera: str, every: int, family: str, seed: int) -> list[dict[str, Any]]:
    """Every item of one annotated episode (its random choices seeded by `seed` and the file)."""
    rng = np.random.default_rng([seed, *path.name.encode()])
    with open_episode(path) as ep:
        out = []
        for step in range(0, ep.num_steps, every):
            out += frame_items(ep, camera, step, family, rng)
    return out


def row_vectors(run_dir: Path, items: Sequence[dict[str, Any]], row: str) -> np.ndarray:
    """(N, D) vectors of a row for `items` (all of one annotated run folder)."""
    by_file: dict[str, list[int]] = {}
    for i, item in enumerate(items):
        by_file.setdefault(item["episode"], []).append(i)
    out: list[np.ndarray | None] = [None] * len(items)
    for name, indices in by_file.items():
        with open_episode(run_dir / name) as ep:
            for i in indices:
                slots = ep.slots(step=items[i]["step"], variant=ROW_VARIANTS[row])
                if slots is None:
                    raise ValueError(f"{run_dir / name}: no {row} slots at step {items[i]['step']}")
                out[i] = np.asarray(slots.slots[items[i]["slot"]], np.float32)
    return np.stack(out) if out else np.zeros((0, 0), np.float32)  # type: ignore[arg-type]


def item_vectors(annotated: dict[str, Path], items: Sequence[dict[str, Any]], row: str) -> np.ndarray:
    """(N, D) vectors of a row for `items` of any run roles (`annotated`: role -> its folder)."""
    parts = {}
    for role in sorted({it["role"] for it in items}):
        idx = [i for i, it in enumerate(items) if it["role"] == role]
        parts[role] = (idx, row_vectors(annotated[role], [items[i] for i in idx], row))
    if not parts:
        return np.zeros((0, 0), np.float32)
    out = np.zeros((len(items), next(v.shape[1] for _, v in parts.values())), np.float32)
    for idx, v in parts.values():
        out[idx] = v
    return out


__all__ = ["item_vectors", "FAMILIES", "MIN_PIXELS", "ROW_FAMILY", "ROW_VARIANTS", "episode_items", "frame_items", "row_vectors"]
