"""Image representations for a visuomotor policy (study A): what each encoder makes of a frame.

A representation is a flat vector per camera frame. Families and the presets built on them:

- slots: the slot model's K = 8 slots merged to exactly M (agglomerative, cosine, complete
  linkage; merged vectors area-weighted, merged slots ordered by mask area). Per merged
  slot "what" is its vector (128) and "where" its mask averaged down to 10 x 10 and
  sharpened as study A does: a softmax over each slot's own 100 cells, scale 100 (a
  heat-map peaked where the slot is; `where_mode="slot"`): M x (128 + 100), 912 for
  M = 4 as in the study. Presets: `slots` (4, what+where), `slots_what` (4, what only),
  `slots6`, `slots8` (the slot-count ablation) and the "where" ablations:
  `slots_where_across` (the earlier design: a softmax across the merged slots per cell,
  scale 10), `slots_where_unmerged` (merged "what", "where" of the K unmerged masks,
  ordered by area: 4 x 128 + 8 x 100) and `slots_occupied` (the merge that sets empty
  slots aside and mixes in mask overlap, `analysis.slot_merge_options`).
- solv: the self-supervised SOLV spatial binder (depth-conditioned, `pipelines.solv_encoder`)
  on the frame and its depth, its 8 slots merged and laid out as the slots family's; or
  OAcE's slots of them (`oace`), with the spatial masks. The fine-tuning comparison
  (study A's OcE_SOLV_SS against OcE_SOLV_YT): `solv_pretrained` (the binder pretrained on
  `act` episodes of split "observe", no object interaction), `solv_finetuned` (that binder
  trained further on the action videos), `solv_act` (the shipped binder, action videos
  only), `solv_oace` (the shipped OAcE MLP on the shipped binder's slots) and
  `solv_oace_finetuned` (an OAcE trained the same way on `solv_finetuned`'s slots);
  `solv_finetuned_occupied` and `solv_oace_finetuned_occupied` are those two with the
  "occupied" merge (the recorded sets are the same; only the policy's merge differs).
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

from analysis.slot_merge import slot_set_arrays
from analysis.slot_merge_options import MERGES, merge_named
from pipelines.encoders import Perception, PerceptionOutput
from pipelines.errors import UsageError
from pipelines.models.merge import cluster_slots
from recorder.records import CameraFrame, SlotSet

WHERE_SIDE = 10
"""Side of the "where" grid each merged mask is averaged down to."""
WHERE_SCALES = {"slot": 100.0, "across": 10.0}
"""Softmax scale per "where" design: "slot" (study A: over each slot's own cells), "across"
(the earlier design here: over the slots, per cell)."""
WHERE_SOURCES = ("merged", "unmerged")
FAMILIES = ("slots", "solv", "conv_vae", "random_cnn", "backbone", "proprio")
SLOT_FAMILIES = ("slots", "solv")
"""Families whose vector is a recorded slot set's, merged (`slot_vector`)."""


@dataclasses.dataclass(frozen=True)
class RepresentationSpec:
    """A named representation.

    Attributes:
        name: Its name in tables and folders.
        family: One of FAMILIES.
        merge_to: slots: merge the K slots to this many.
        where: slots: append a 10 x 10 "where" grid per slot.
        where_mode: "slot" (study A's per-slot spatial softmax, scale 100) or "across" (a
            softmax across the slots per cell, scale 10: the design before).
        where_from: "merged" (a grid per merged slot) or "unmerged" (per slot of the K).
        merge: "vector" (cosine on the slot vectors: the merge the metrics score) or
            "occupied" (empty slots set aside, cosine mixed with mask overlap).
        binder: solv: the spatial binder's checkpoint name (`pipelines.encoders.DEFAULTS`).
        oace: solv: the checkpoint name of the OAcE MLP whose slots of the binder's are the
            representation ("oace": the shipped one, trained on the shipped binder
            "solv_spatial"; "oace_finetuned": on "solv_finetuned"), "" for the binder's.
    """

    name: str
    family: str
    merge_to: int = 4
    where: bool = True
    where_mode: str = "slot"
    where_from: str = "merged"
    merge: str = "vector"
    binder: str = "solv_spatial"
    oace: str = ""

    def __post_init__(self) -> None:
        if isinstance(self.oace, bool):  # the first SOLV BC checkpoints stored a flag
            object.__setattr__(self, "oace", "oace" if self.oace else "")
        if self.family not in FAMILIES:
            raise UsageError(f"unknown representation family {self.family!r} (known: {', '.join(FAMILIES)})")
        for key, known in (("where_mode", tuple(WHERE_SCALES)), ("where_from", WHERE_SOURCES), ("merge", MERGES)):
            if getattr(self, key) not in known:
                raise UsageError(f"{key} must be one of {', '.join(known)}, got {getattr(self, key)!r}")

    @classmethod
    def from_checkpoint(cls, facts: dict[str, Any]) -> RepresentationSpec:
        """The spec a BC checkpoint stored; one trained before the "where" designs existed
        used the across-slots "where"."""
        return cls(**{"where_mode": "across", **facts})

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


PRESETS: dict[str, RepresentationSpec] = {
    spec.name: spec
    for spec in (
        RepresentationSpec("slots", "slots", 4, True),
        RepresentationSpec("slots_what", "slots", 4, False),
        RepresentationSpec("slots6", "slots", 6, True),
        RepresentationSpec("slots8", "slots", 8, True),
        RepresentationSpec("slots_where_across", "slots", 4, True, where_mode="across"),
        RepresentationSpec("slots_where_unmerged", "slots", 4, True, where_from="unmerged"),
        RepresentationSpec("slots_occupied", "slots", 4, True, merge="occupied"),
        RepresentationSpec("solv_pretrained", "solv", 4, True, binder="solv_pretrained"),
        RepresentationSpec("solv_finetuned", "solv", 4, True, binder="solv_finetuned"),
        RepresentationSpec("solv_act", "solv", 4, True),
        RepresentationSpec("solv_oace", "solv", 4, True, oace="oace"),
        RepresentationSpec("solv_oace_finetuned", "solv", 4, True, binder="solv_finetuned", oace="oace_finetuned"),
        RepresentationSpec("solv_finetuned_occupied", "solv", 4, True, binder="solv_finetuned", merge="occupied"),
        RepresentationSpec("solv_oace_finetuned_occupied", "solv", 4, True, binder="solv_finetuned",
                           oace="oace_finetuned", merge="occupied"),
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


def where_grids(masks: np.ndarray, mode: str) -> np.ndarray:
    """(M, 100) "where" grids of masks (M, H, W): each averaged down to 10 x 10, then
    sharpened by `mode`'s softmax (`WHERE_SCALES`)."""
    grid = F.adaptive_avg_pool2d(torch.from_numpy(masks.astype(np.float32))[None], WHERE_SIDE)[0]
    grid = grid.reshape(len(grid), -1)
    return torch.softmax(WHERE_SCALES[mode] * grid, dim=1 if mode == "slot" else 0).numpy()


def slot_vector(slots: SlotSet, merge_to: int, where: bool, *, where_mode: str = "slot",
                where_from: str = "merged", merge: str = "vector") -> np.ndarray:
    """The flat "what (+ where)" vector of a recorded slot set, merged to `merge_to`
    (the arguments are `RepresentationSpec`'s)."""
    merged = merge_named(slots, merge_to, merge)
    what = merged.slots.astype(np.float32)
    if not where:
        return what.reshape(-1)
    if where_from == "merged":  # per merged slot: its vector, then its grid
        return np.concatenate([what, where_grids(merged.masks, where_mode)], axis=1).reshape(-1).astype(np.float32)
    _, masks = slot_set_arrays(slots)  # the K unmerged masks, largest first (slot order is arbitrary)
    masks = masks[np.argsort(-masks.reshape(len(masks), -1).sum(axis=1), kind="stable")]
    return np.concatenate([what.reshape(-1), where_grids(masks, where_mode).reshape(-1)]).astype(np.float32)


def spec_vector(spec: RepresentationSpec, slots: SlotSet) -> np.ndarray:
    """`slot_vector` with a spec's settings."""
    return slot_vector(slots, spec.merge_to, spec.where, where_mode=spec.where_mode,
                       where_from=spec.where_from, merge=spec.merge)


class Encoded(NamedTuple):
    """One frame through one family's model: the records to store and/or raw features."""

    output: PerceptionOutput | None
    features: np.ndarray | None


class RandomCNN(torch.nn.Module):
    """The slot model's CNN encoder, randomly initialised (seed 0) and frozen; `forward`
    average-pools its (B, 64, R/4, R/4) feature map to 4 x 4."""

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
        checkpoints: Overrides of the shipped checkpoints (`pipelines.encoders.DEFAULTS`).
        backbone: The ViT weights file (family "backbone").
        binder, oace: Family "solv": the spatial binder's checkpoint name, and that of the
            OAcE whose slots are the representation ("": the binder's; `RepresentationSpec`).

    Raises:
        ValueError: Unknown family, or "backbone" without a weights file.
    """

    def __init__(self, family: str, camera: str, *, checkpoints: dict[str, pathlib.Path] | None = None,
                 backbone: pathlib.Path | None = None, binder: str = "solv_spatial", oace: str = "") -> None:
        self.family, self.camera = family, camera
        self.perception: Perception | None = None
        self.net: torch.nn.Module | None = None
        self.solv: Any = None
        self.hashes: dict[str, str] = {}
        if family == "solv":
            from pipelines.encoders import DEFAULTS
            from pipelines.solv_encoder import SolvEncoder

            paths = {**DEFAULTS, **{k: pathlib.Path(v) for k, v in (checkpoints or {}).items()}}
            for name in (binder, oace):
                if name and name not in paths:
                    raise UsageError(f"unknown SOLV checkpoint {name!r} (known: {', '.join(paths)})")
            stages = {"solv_spatial": paths[binder], **({"oace": paths[oace]} if oace else {})}
            self.solv = SolvEncoder(camera, stages, names={"solv_spatial": binder, **({"oace": oace} if oace else {})})
            self.hashes = dict(self.solv.hashes)
        elif family in ("slots", "conv_vae"):
            self.perception = Perception(camera, ["slots" if family == "slots" else "vae"],
                                         checkpoints=checkpoints)
            self.hashes = dict(self.perception.hashes)
        elif family == "random_cnn":
            self.net = RandomCNN()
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
        if self.solv is not None:
            return self.encode_frames([frame])[0]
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

    def encode_frames(self, frames: list[CameraFrame]) -> list[Encoded]:
        """`self(frame)` of each frame; a SOLV binder encodes them in one batch (the same sets
        up to float rounding)."""
        if self.solv is None or not frames:
            return [self(f) for f in frames]
        x = torch.cat([Perception._input(f.rgb, self.solv.resolution) for f in frames])
        depths = [f.depth for f in frames]
        depth = None if any(d is None for d in depths) else np.stack(depths)  # type: ignore[arg-type]
        sets = self.solv.frames(x, frames[0].rgb.shape[:2], depth)
        return [Encoded(PerceptionOutput(self._solv_set(*pair), None, None), None) for pair in sets]

    def _solv_set(self, spatial: SlotSet, oace: SlotSet | None) -> SlotSet:
        """The binder's set; with OAcE, OAcE's slots on the binder's masks, merged by their
        own vectors (the set the policy's vector is of)."""
        if oace is None:
            return spatial
        assignment = None if spatial.assignment is None else cluster_slots(oace.slots, num=self.solv.merge_to)
        return SlotSet(spatial.camera, oace.slots, spatial.masks,
                       None if assignment is None else assignment.astype(np.int32), oace.source)


def encoder_key(spec: RepresentationSpec) -> tuple[str, str, str]:
    """Specs with equal keys share one `FamilyEncoder` (and one encoding of a frame)."""
    return (spec.family, spec.binder, spec.oace) if spec.family == "solv" else (spec.family, "", "")


def family_encoder(spec: RepresentationSpec, camera: str, *, checkpoints: dict[str, pathlib.Path] | None = None,
                   backbone: pathlib.Path | None = None) -> FamilyEncoder:
    """The `FamilyEncoder` of a spec."""
    return FamilyEncoder(spec.family, camera, checkpoints=checkpoints, backbone=backbone, binder=spec.binder,
                         oace=spec.oace)


def vector(spec: RepresentationSpec, encoded: Encoded) -> np.ndarray:
    """The representation vector of an encoded frame."""
    if spec.family in SLOT_FAMILIES:
        assert encoded.output is not None and encoded.output.slots is not None
        return spec_vector(spec, encoded.output.slots)
    if spec.family == "conv_vae":
        assert encoded.output is not None and encoded.output.latent is not None
        return encoded.output.latent.mean.astype(np.float32)
    assert encoded.features is not None
    return encoded.features
