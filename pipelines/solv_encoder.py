"""The SOLV encoder on recorded frames: spatial slots, temporal-binder slots, OAcE slots.

Per frame the spatial binder (a `SlotAutoencoder` trained without labels,
`pipelines.training.slots` with `mask_source="depth"`) gives slots and masks, recorded on
`/perception/slots` with the 8 -> 4 merge; OAcE maps them to `/perception/slots/oace`. The
temporal binder needs the T frames centred on a frame, so its slots of frame t are written
once frame t + T//2 is in (at frame t's time, on `/perception/slots/temporal`), and the
last T//2 frames' at the episode's end (`flush`), with the window clamped to the episode
(its first and last frame repeated), as at its start. Slot k of every variant is slot k of
the spatial set: variants are recorded with empty (K, 0, 0) masks, meaning the spatial set's
(`recorder.schema.SLOT_VARIANT_PREFIX`).
"""

from __future__ import annotations

import pathlib

import numpy as np
import torch

from pipelines.errors import PipelineError
from pipelines.models.merge import cluster_slots
from pipelines.models.registry import file_hash, load_checkpoint
from pipelines.training.slots import depth_conditioning
from recorder.records import AffordancePrediction, ModelSource, SlotSet

MODELS: tuple[str, ...] = ("solv_spatial", "temporal_binder", "oace")
"""Checkpoint names of the three stages (`--checkpoint solv_spatial=PATH`, ...)."""
VARIANTS: tuple[str, ...] = ("temporal", "oace")
"""Slot variants recorded beside the spatial slots."""
HEADS: dict[str, str] = {"spatial": "acm_spatial", "temporal": "acm_temporal", "oace": "acm_oace"}
"""Slots scored -> checkpoint name of the affordance head (ACM) trained on them; each head
given scores every slot of its set: the spatial set's on `/perception/affordances`, a
variant's on `/perception/affordances/<variant>`."""


class SolvEncoder:
    """The three frozen stages, with the frame buffer the temporal binder needs.

    The depth segments of the last frame segmented are kept (for every instance): the
    binders of several representations encoding one frame segment it once.

    Args:
        camera: The camera encoded.
        paths: Checkpoint of each of MODELS, and of any of HEADS' values (optional). Without
            "temporal_binder" (and "oace") only `frames` works: the spatial slots (and OAcE's)
            of single frames, what a visuomotor policy's representation needs.
        merge_to: Merged groups recorded with the spatial slots (None: no merge).
        iterations: Slot-binding iterations of the spatial binder (None: those it was
            trained with; the slot-iterations ablation varies them at inference).
        names: Stage of MODELS -> its checkpoint's name in provenance and `hashes`, for
            stages other than the shipped ones (e.g. {"solv_spatial": "solv_pretrained"}).
    """

    _last_segments: tuple[tuple[int, float, tuple[int, ...]], np.ndarray, torch.Tensor, np.ndarray | None] | None = None

    def __init__(self, camera: str, paths: dict[str, pathlib.Path], *, merge_to: int | None = 4,
                 iterations: int | None = None, names: dict[str, str] | None = None) -> None:
        self.camera = camera
        self.merge_to = merge_to
        self.spatial, _ = load_checkpoint(paths["solv_spatial"], expect="slots")
        if iterations is not None:
            if iterations < 1:
                raise ValueError(f"iterations must be >= 1, got {iterations}")
            self.spatial.slot_attention.iterations = int(iterations)
        self.iterations = iterations
        self.names = {**{m: m for m in MODELS}, **(names or {})}
        self.binder = self.oace = None
        if "temporal_binder" in paths:
            self.binder, _ = load_checkpoint(paths["temporal_binder"], expect="temporal_binder")
        if "oace" in paths:
            self.oace, _ = load_checkpoint(paths["oace"], expect="oace")
        for model in (self.spatial, self.binder, self.oace):
            if model is not None:
                model.eval()
        self.hashes = {self.names[m]: file_hash(paths[m]) for m in MODELS if m in paths}
        self.heads = {}
        for scored, name in HEADS.items():
            if name in paths and pathlib.Path(paths[name]).is_file():
                self.heads[scored], _ = load_checkpoint(paths[name], expect="affordance")
                self.heads[scored].eval()
                self.hashes[name] = file_hash(paths[name])
        self._buffer: list[tuple[int, torch.Tensor, SlotSet]] = []
        self._written = 0

    @property
    def resolution(self) -> int:
        return int(self.spatial.config.resolution)

    @property
    def needs_depth(self) -> bool:
        """Whether the spatial binder starts from the depth segmenter's pieces (the camera's
        depth frames are then an input)."""
        return self.spatial.config.slot_init == "segments"

    def segments(self, depth: np.ndarray | None, x: torch.Tensor | None = None) -> torch.Tensor | None:
        """What the spatial binder starts from, for (N, H, W) depth frames (metres) and the
        binder's (N, 3, R, R) inputs `x` (needed when its config joins depth pieces by colour);
        None when it needs none.

        Raises:
            PipelineError: The binder needs depth and `depth` is None.
        """
        if not self.needs_depth:
            return None
        if depth is None:
            raise PipelineError(f"the SOLV spatial binder starts from depth segments: {self.camera!r} has no depth frames")
        depth = np.asarray(depth, np.float32)
        config = self.spatial.config
        joined = config.joins_colour
        key = (config.resolution, config.colour_join, config.hue_join, depth.shape)
        rgb = x.numpy() if joined and x is not None else None
        memo = SolvEncoder._last_segments  # binders of several rows see the same frame in turn
        if (memo is not None and memo[0] == key and np.array_equal(memo[1], depth)
                and (not joined or (rgb is not None and memo[3] is not None and np.array_equal(memo[3], rgb)))):
            return memo[2]
        segments = depth_conditioning(depth, self.spatial.config, x)
        SolvEncoder._last_segments = (key, depth.copy(), segments, rgb)
        return segments

    def source(self, model: str) -> ModelSource:
        """Provenance of a stage's output; the spatial binder's names overridden iterations."""
        name = self.names.get(model, model)
        label = name if model != "solv_spatial" or self.iterations is None else f"{name}@{self.iterations}it"
        return ModelSource(label, self.hashes[name], self.resolution, self.resolution, "rgb")

    @torch.no_grad()
    def score(self, scored: str, slot_set: SlotSet) -> AffordancePrediction | None:
        """Affordances of every slot of a set by the head trained on `scored`'s slots (a key
        of HEADS), or None without that head."""
        head = self.heads.get(scored)
        if head is None:
            return None
        probs = head(torch.from_numpy(np.array(slot_set.slots, np.float32))).probabilities.numpy().astype(np.float32)
        return AffordancePrediction(self.camera, np.arange(len(slot_set.slots), dtype=np.int32), probs,
                                    self.source(HEADS[scored]))

    def _spatial_set(self, vectors: torch.Tensor, soft: torch.Tensor, frame_size: tuple[int, int]) -> SlotSet:
        if soft.shape[-2:] != frame_size:
            soft = torch.nn.functional.interpolate(soft[None], size=frame_size, mode="bilinear")[0]
        quantised = np.round(soft.numpy() * 255.0).astype(np.uint8)
        numpy_vectors = vectors.numpy().astype(np.float32)
        assignment = None
        if self.merge_to is not None and self.merge_to < len(numpy_vectors):
            assignment = cluster_slots(numpy_vectors, num=self.merge_to).astype(np.int32)
        return SlotSet(self.camera, numpy_vectors, quantised, assignment, self.source("solv_spatial"))

    def _variant(self, vectors: torch.Tensor, spatial: SlotSet, model: str) -> SlotSet:
        shared = np.zeros((len(vectors), 0, 0), np.uint8)  # the spatial set's masks
        return SlotSet(self.camera, vectors.numpy().astype(np.float32), shared, spatial.assignment, self.source(model))

    def _windows(self, centres: np.ndarray, upto: int) -> np.ndarray:
        """(n, T) frame indices of the clips centred on `centres` (n,), clamped to [0, upto]."""
        half = self.binder.config.frames // 2
        return np.clip(centres[:, None] + np.arange(-half, half + 1)[None], 0, upto)

    def _sets(self, x: torch.Tensor, frame_size: tuple[int, int],
              segments: torch.Tensor | None) -> tuple[list[tuple[SlotSet, SlotSet | None]], torch.Tensor]:
        """((spatial set, OAcE set or None) per input, the (N, K, D) spatial slots) of (N, 3,
        R, R) inputs and what the binder starts from, in one batch."""
        out = self.spatial(x, segments)
        oace = None if self.oace is None else self.oace(out.slots)
        sets = []
        for i in range(len(x)):
            spatial = self._spatial_set(out.slots[i], out.masks[i], frame_size)
            sets.append((spatial, None if oace is None else self._variant(oace[i], spatial, "oace")))
        return sets, out.slots

    @torch.no_grad()
    def episode(self, x: torch.Tensor, frame_size: tuple[int, int], depth: np.ndarray | None = None, *,
                segments: torch.Tensor | None = None) -> list[tuple[SlotSet, SlotSet, SlotSet]]:
        """(spatial, OAcE, temporal) sets of every frame of a whole episode's (N, 3, R, R)
        inputs and (N, H, W) depth frames (or their `segments`, already computed), batched
        (what `__call__` then `flush` give frame by frame)."""
        sets, slots = self._sets(x, frame_size, segments if segments is not None else self.segments(depth, x))
        bound = self.binder(slots[torch.from_numpy(self._windows(np.arange(len(x)), len(x) - 1))])
        return [(spatial, oace, self._variant(bound[i], spatial, "temporal_binder"))  # type: ignore[misc]
                for i, (spatial, oace) in enumerate(sets)]

    @torch.no_grad()
    def frames(self, x: torch.Tensor, frame_size: tuple[int, int],
               depth: np.ndarray | None = None) -> list[tuple[SlotSet, SlotSet | None]]:
        """(spatial set, OAcE set or None without OAcE) of each of (N, 3, R, R) inputs and
        (N, H, W) depth frames (needed by a depth-conditioned binder), in one batch."""
        return self._sets(x, frame_size, self.segments(depth, x))[0]

    @torch.no_grad()
    def __call__(self, x: torch.Tensor, time_ns: int, frame_size: tuple[int, int],
                 depth: np.ndarray | None = None) -> tuple[SlotSet, SlotSet, list[tuple[int, SlotSet]]]:
        """(spatial set, OAcE set, temporal sets now due as (time, set)) of one (1, 3, R, R)
        input and its (H, W) depth frame (needed by a depth-conditioned binder)."""
        assert self.oace is not None and self.binder is not None, "the temporal stages need every checkpoint of MODELS"
        sets, slots = self._sets(x, frame_size, self.segments(None if depth is None else depth[None], x))
        spatial, oace = sets[0]
        self._buffer.append((int(time_ns), slots[0], spatial))
        return spatial, oace, self._due(final=False)  # type: ignore[return-value]

    def flush(self) -> list[tuple[int, SlotSet]]:
        """The temporal sets of the episode's last frames; the buffer starts afresh."""
        out = self._due(final=True)
        self._buffer, self._written = [], 0
        return out

    @torch.no_grad()
    def _due(self, *, final: bool) -> list[tuple[int, SlotSet]]:
        half = self.binder.config.frames // 2
        last = len(self._buffer) - 1
        out = []
        while self._written <= last and (final or self._written + half <= last):
            j = self._written
            upto = last if final else j + half
            window = self._windows(np.array([j]), upto)[0]
            clip = torch.stack([self._buffer[int(k)][1] for k in window])[None]  # (1, T, K, D)
            time_ns, _, spatial = self._buffer[j]
            out.append((time_ns, self._variant(self.binder(clip)[0], spatial, "temporal_binder")))
            self._written += 1
        return out


__all__ = ["HEADS", "MODELS", "VARIANTS", "SolvEncoder"]
