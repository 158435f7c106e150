"""Perception encoders run on recorded frames: slot masks, affordances, VAE latents.

`Perception` loads checkpoints (the shipped defaults in `pipelines/checkpoints/` unless
told otherwise) and turns one camera frame into the records the recorder writes:
`SlotSet` (slot vectors, soft masks quantised to uint8 = round(255 m), the assignment of
the K slots merged to `merge_to`), `AffordancePrediction` (per slot) and `Latent`
(conv VAE mean, log-variance and the reconstruction image).
"""

from __future__ import annotations

import dataclasses
import pathlib
from collections.abc import Sequence

import numpy as np
import torch
from torch.nn import functional as F

from pipelines.errors import UsageError
from pipelines.models.merge import cluster_slots
from pipelines.models.registry import file_hash, load_checkpoint
from recorder.records import AffordancePrediction, CameraFrame, Latent, ModelSource, SlotSet

CHECKPOINTS = pathlib.Path(__file__).resolve().parent / "checkpoints"
DEFAULTS: dict[str, pathlib.Path] = {
    "slots": CHECKPOINTS / "slots_close64.pt",
    "affordance": CHECKPOINTS / "affordance_close64.pt",
    "conv_vae": CHECKPOINTS / "conv_vae_close64.pt",
}
"""Shipped checkpoints (regenerate with the commands in pipelines/checkpoints/README.md)."""
ENCODERS: tuple[str, ...] = ("slots", "vae")
"""Names `record --encoder` accepts: slots (+ the affordance head) and the conv VAE."""


@dataclasses.dataclass
class PerceptionOutput:
    """The records of one frame."""

    slots: SlotSet | None
    affordances: AffordancePrediction | None
    latent: Latent | None
    latents: tuple[Latent, ...] = ()
    """Further latents (a latent controller's current, goal and predicted latents)."""


class Perception:
    """Frozen models applied to one camera's frames.

    Args:
        camera: The camera whose frames are encoded.
        encoders: Which of ENCODERS to run.
        checkpoints: Overrides of DEFAULTS by model name.
        merge_to: Merge the K slots to this many (recorded as the assignment), or None.

    Raises:
        ValueError: Unknown encoder name; CheckpointError for a bad checkpoint.
    """

    def __init__(
        self,
        camera: str,
        encoders: Sequence[str],
        *,
        checkpoints: dict[str, pathlib.Path] | None = None,
        merge_to: int | None = 4,
    ) -> None:
        unknown = sorted(set(encoders) - set(ENCODERS))
        if unknown:
            raise UsageError(f"unknown encoder(s) {', '.join(unknown)} (known: {', '.join(ENCODERS)})")
        paths = {**DEFAULTS, **(checkpoints or {})}
        self.camera = camera
        self.merge_to = merge_to
        self.hashes: dict[str, str] = {}
        self.slots = self.affordance = self.vae = None
        if "slots" in encoders:
            self.slots, _ = load_checkpoint(paths["slots"], expect="slots")
            self.hashes["slots"] = file_hash(paths["slots"])
            if paths["affordance"].is_file():
                self.affordance, _ = load_checkpoint(paths["affordance"], expect="affordance")
                self.hashes["affordance"] = file_hash(paths["affordance"])
        if "vae" in encoders:
            self.vae, _ = load_checkpoint(paths["conv_vae"], expect="conv_vae")
            self.hashes["conv_vae"] = file_hash(paths["conv_vae"])

    @property
    def name(self) -> str:
        """Encoder name for the episode facts, e.g. "slots+affordance+conv_vae"."""
        return "+".join(self.hashes)

    def _source(self, model: str, *, size: int | None = None) -> ModelSource:
        """What produced an output: the checkpoint's hash and the (square) input it was fed."""
        if size is None:
            size = {"slots": self.slots, "conv_vae": self.vae}[model].config.resolution
        return ModelSource(model, self.hashes[model], size, size, "rgb")

    @staticmethod
    def _input(rgb: np.ndarray, size: int) -> torch.Tensor:
        x = torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1)[None].float() / 255.0
        if x.shape[-1] != size:
            x = F.interpolate(x, size=(size, size), mode="bilinear", antialias=True)
        return x

    @torch.no_grad()
    def __call__(self, frame: CameraFrame) -> PerceptionOutput:
        slots_rec = aff_rec = latent = None
        if self.slots is not None:
            out = self.slots(self._input(frame.rgb, self.slots.config.resolution))
            vectors = out.slots[0].numpy().astype(np.float32)
            masks = out.masks[0]
            if masks.shape[-1] != frame.rgb.shape[1]:
                masks = F.interpolate(masks[None], size=frame.rgb.shape[:2], mode="bilinear")[0]
            quantised = np.round(masks.numpy() * 255.0).astype(np.uint8)
            assignment = None
            if self.merge_to is not None and self.merge_to < len(vectors):
                assignment = cluster_slots(vectors, num=self.merge_to).astype(np.int32)
            slots_rec = SlotSet(self.camera, vectors, quantised, assignment, self._source("slots"))
            if self.affordance is not None:
                probs = self.affordance(out.slots[0]).probabilities.numpy().astype(np.float32)
                aff_rec = AffordancePrediction(self.camera, np.arange(len(vectors), dtype=np.int32), probs,
                                               self._source("affordance", size=self.slots.config.resolution))
        if self.vae is not None:
            out = self.vae(self._input(frame.rgb, self.vae.config.resolution))
            recon = (out.reconstruction[0].permute(1, 2, 0).numpy() * 255.0).round().astype(np.uint8)
            latent = Latent("conv_vae", out.mean[0].numpy().astype(np.float32),
                            out.logvar[0].numpy().astype(np.float32), recon, camera=self.camera,
                            source=self._source("conv_vae"))
        return PerceptionOutput(slots_rec, aff_rec, latent)
