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
    "solv_spatial": CHECKPOINTS / "solv_spatial_act64.pt",
    "temporal_binder": CHECKPOINTS / "solv_temporal_act64.pt",
    "oace": CHECKPOINTS / "solv_oace_act64.pt",
    "acm_spatial": CHECKPOINTS / "acm_spatial_act64.pt",
    "acm_temporal": CHECKPOINTS / "acm_temporal_act64.pt",
    "acm_oace": CHECKPOINTS / "acm_oace_act64.pt",
    "solv_pretrained": CHECKPOINTS / "solv_pretrained_observe64.pt",
    "solv_finetuned": CHECKPOINTS / "solv_finetuned_act64.pt",
    "oace_finetuned": CHECKPOINTS / "solv_oace_finetuned64.pt",
}
"""Shipped checkpoints (regenerate with the commands in pipelines/checkpoints/README.md)."""
ENCODERS: tuple[str, ...] = ("slots", "vae", "solv")
"""Names `record --encoder` accepts: slots (+ the affordance head), the conv VAE, and SOLV
(self-supervised spatial slots, temporal-binder and OAcE slots: `pipelines.solv_encoder`)."""


@dataclasses.dataclass
class PerceptionOutput:
    """The records of one frame."""

    slots: SlotSet | None
    affordances: AffordancePrediction | None
    latent: Latent | None
    latents: tuple[Latent, ...] = ()
    """Further latents (a latent controller's current, goal and predicted latents)."""
    variants: tuple[tuple[str, int, SlotSet], ...] = ()
    """(variant, sim time, slot set) of slot variants to write (SOLV's "oace" of this frame,
    "temporal" of an earlier frame once its clip is complete)."""
    variant_affordances: tuple[tuple[str, int, AffordancePrediction], ...] = ()
    """(variant, sim time, prediction) of the heads that score slot variants' slots."""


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
        if "slots" in encoders and "solv" in encoders:
            raise UsageError("--encoder slots and --encoder solv both write /perception/slots: pick one")
        paths = {**DEFAULTS, **{k: pathlib.Path(v) for k, v in (checkpoints or {}).items()}}
        self.camera = camera
        self.merge_to = merge_to
        self.hashes: dict[str, str] = {}
        self.slots = self.affordance = self.vae = None
        self.solv = None
        if "solv" in encoders:
            from pipelines.solv_encoder import SolvEncoder

            self.solv = SolvEncoder(camera, paths, merge_to=merge_to)
            self.hashes.update(self.solv.hashes)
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

    def flush(self) -> PerceptionOutput | None:
        """Outputs still due at the episode's end (SOLV's last temporal slot sets), or None;
        the next frame starts a new episode."""
        if self.solv is None:
            return None
        variants = tuple(("temporal", t, s) for t, s in self.solv.flush())
        return PerceptionOutput(None, None, None, variants=variants, variant_affordances=self._scored(variants))

    def _scored(self, variants: Sequence[tuple[str, int, SlotSet]]) -> tuple[tuple[str, int, AffordancePrediction], ...]:
        assert self.solv is not None
        out = []
        for variant, time_ns, slot_set in variants:
            prediction = self.solv.score(variant, slot_set)
            if prediction is not None:
                out.append((variant, time_ns, prediction))
        return tuple(out)

    @torch.no_grad()
    def __call__(self, frame: CameraFrame, time_ns: int = 0) -> PerceptionOutput:
        slots_rec = aff_rec = latent = None
        variants: list[tuple[str, int, SlotSet]] = []
        scored: tuple[tuple[str, int, AffordancePrediction], ...] = ()
        if self.solv is not None:
            x = self._input(frame.rgb, self.solv.resolution)
            slots_rec, oace, due = self.solv(x, time_ns, frame.rgb.shape[:2], frame.depth)
            variants = [("oace", time_ns, oace), *(("temporal", t, s) for t, s in due)]
            aff_rec = self.solv.score("spatial", slots_rec)
            scored = self._scored(variants)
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
        return PerceptionOutput(slots_rec, aff_rec, latent, variants=tuple(variants), variant_affordances=scored)
