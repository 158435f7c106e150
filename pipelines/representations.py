"""Image representations for a visuomotor policy (study A): what each encoder makes of a frame.

A representation is a flat vector per camera frame. Families and the presets built on them:

- slots: the slot model's K = 8 slots merged to exactly M (agglomerative, cosine, complete
  linkage; merged vectors area-weighted, merged slots ordered by mask area). Per merged
  slot "what" is its vector (128) and "where" its mask averaged down to 10 x 10 and
  sharpened by a scaled softmax across the slots (scale 10): M x (128 + 100), 912 for
  M = 4 as in the study. Presets: `slots` (4, what+where), `slots_what` (4, what only),
  `slots6`, `slots8` (the slot-count ablation).
- conv_vae: the convolutional VAE's posterior mean.
- random_cnn: the slot model's CNN, randomly initialised (seed 0) and frozen, average-pooled
  to 4 x 4 (a floor: what a policy gets from an untrained encoder of similar size).
- backbone: a pretrained ViT from a local weights file (DINOv2 layout), mean-pooled tokens.
- proprio: no image at all (the joint angles the policy always sees).

The slots and conv_vae families compute their vectors from the records the episode stores
(`SlotSet`, `Latent`), so a vector can always be recomputed from a recording.
"""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Any, NamedTuple

import numpy as np
import torch
from torch.nn import functional as F

from analysis.slot_merge import merge_slot_set
from pipelines.encoders import Perception, PerceptionOutput
from pipelines.errors import UsageError
from recorder.records import CameraFrame, SlotSet

WHERE_SIDE = 10
"""Side of the "where" grid each merged mask is averaged down to."""
WHERE_SCALE = 10.0
"""Scale of the softmax (across slots) that sharpens the "where" grids."""
FAMILIES = ("slots", "conv_vae", "random_cnn", "backbone", "proprio")


@dataclasses.dataclass(frozen=True)
class RepresentationSpec:
    """A named representation.

    Attributes:
        name: Its name in tables and folders.
        family: One of FAMILIES.
        merge_to: slots: merge the K slots to this many.
        where: slots: append each merged slot's 10 x 10 "where" grid.
    """

    name: str
    family: str
    merge_to: int = 4
    where: bool = True

    def __post_init__(self) -> None:
        if self.family not in FAMILIES:
            raise UsageError(f"unknown representation family {self.family!r} (known: {', '.join(FAMILIES)})")

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


PRESETS: dict[str, RepresentationSpec] = {
    spec.name: spec
    for spec in (
        RepresentationSpec("slots", "slots", 4, True),
        RepresentationSpec("slots_what", "slots", 4, False),
        RepresentationSpec("slots6", "slots", 6, True),
        RepresentationSpec("slots8", "slots", 8, True),
        RepresentationSpec("conv_vae", "conv_vae"),
        RepresentationSpec("random_cnn", "random_cnn"),
        RepresentationSpec("backbone", "backbone"),
        RepresentationSpec("proprio", "proprio"),
    )
}
"""Representations by name (`experiment bc-pour` config key `encoders`)."""


def get_spec(name: str) -> RepresentationSpec:
    """The preset called `name`.

    Raises:
        ValueError: Unknown name.
    """
    try:
        return PRESETS[name]
    except KeyError:
        raise UsageError(f"unknown encoder {name!r} (known: {', '.join(PRESETS)})") from None


def slot_vector(slots: SlotSet, merge_to: int, where: bool) -> np.ndarray:
    """The flat "what (+ where)" vector of a recorded slot set, merged to `merge_to`."""
    merged = merge_slot_set(slots, merge_to)  # the merge the segmentation metrics score
    what = merged.slots.astype(np.float32)
    if not where:
        return what.reshape(-1)
    grid = F.adaptive_avg_pool2d(torch.from_numpy(merged.masks.astype(np.float32))[None],
                                 WHERE_SIDE)[0]  # (M, 10, 10)
    grid = torch.softmax(WHERE_SCALE * grid, dim=0).reshape(len(grid), -1).numpy()
    return np.concatenate([what, grid], axis=1).reshape(-1).astype(np.float32)


class Encoded(NamedTuple):
    """One frame through one family's model: the records to store and/or raw features."""

    output: PerceptionOutput | None
    features: np.ndarray | None


class _RandomCNN(torch.nn.Module):
    def __init__(self) -> None:
        super().__init__()
        from pipelines.models.slot_attention import SlotAutoencoder, SlotConfig

        generator_state = torch.random.get_rng_state()
        torch.manual_seed(0)
        self.cnn = SlotAutoencoder(SlotConfig()).encoder
        torch.random.set_rng_state(generator_state)
        self.eval()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.adaptive_avg_pool2d(self.cnn(x), 4).flatten(1)


class FamilyEncoder:
    """A family's frozen model applied to one camera's frames.

    Args:
        family: One of FAMILIES.
        camera: The camera it sees.
        checkpoints: Overrides of the shipped slot/affordance/conv_vae checkpoints.
        backbone: The ViT weights file (family "backbone").

    Raises:
        ValueError: Unknown family, or "backbone" without a weights file.
    """

    def __init__(self, family: str, camera: str, *, checkpoints: dict[str, pathlib.Path] | None = None,
                 backbone: pathlib.Path | None = None) -> None:
        self.family, self.camera = family, camera
        self.perception: Perception | None = None
        self.net: torch.nn.Module | None = None
        self.hashes: dict[str, str] = {}
        if family in ("slots", "conv_vae"):
            self.perception = Perception(camera, ["slots" if family == "slots" else "vae"],
                                         checkpoints=checkpoints)
            self.hashes = dict(self.perception.hashes)
        elif family == "random_cnn":
            self.net = _RandomCNN()
        elif family == "backbone":
            if backbone is None:
                raise UsageError("the backbone encoder needs a weights file (config key `backbone`)")
            from pipelines.models.backbone import load_vit
            from pipelines.models.registry import file_hash

            self.net = load_vit(backbone)
            self.hashes = {"backbone": file_hash(backbone)}
        elif family != "proprio":
            raise UsageError(f"unknown representation family {family!r}")

    @property
    def name(self) -> str | None:
        """The encoder name an episode records (None when nothing is recorded)."""
        return self.perception.name if self.perception is not None else None

    @torch.no_grad()
    def __call__(self, frame: CameraFrame | None) -> Encoded:
        if self.family == "proprio":
            return Encoded(None, np.zeros(0, np.float32))
        assert frame is not None, f"the {self.family} encoder needs a frame"
        if self.perception is not None:
            return Encoded(self.perception(frame), None)
        if self.net is None:
            return Encoded(None, np.zeros(0, np.float32))
        x = torch.from_numpy(np.ascontiguousarray(frame.rgb)).permute(2, 0, 1)[None].float() / 255.0
        if self.family == "random_cnn":
            if x.shape[-1] != 64:
                x = F.interpolate(x, size=(64, 64), mode="bilinear", antialias=True)
            return Encoded(None, self.net(x)[0].numpy().astype(np.float32))
        x = F.interpolate(x, size=(112, 112), mode="bilinear", antialias=True)
        mean = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
        std = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)
        return Encoded(None, self.net((x - mean) / std).mean(dim=1)[0].numpy().astype(np.float32))


def vector(spec: RepresentationSpec, encoded: Encoded) -> np.ndarray:
    """The representation vector of an encoded frame."""
    if spec.family == "slots":
        assert encoded.output is not None and encoded.output.slots is not None
        return slot_vector(encoded.output.slots, spec.merge_to, spec.where)
    if spec.family == "conv_vae":
        assert encoded.output is not None and encoded.output.latent is not None
        return encoded.output.latent.mean.astype(np.float32)
    assert encoded.features is not None
    return encoded.features
