"""A trained behaviour-cloning policy as a controller (`--policy bc:<checkpoint.pt>`).

Every `replan` steps (10: the whole chunk) it encodes its camera's current frame with the
frozen encoder the policy was trained on, predicts the next 10 joint targets from the
representation and the joint angles, and follows them; the encoder's outputs (slot sets,
affordances, latents) are recorded at those steps.

`--policy bc-ensemble:<checkpoint.pt>[@k]` executes chunks with temporal ensembling (ACT,
Zhao et al. 2023): it queries every k steps (default 2) and follows, at each step, the
average of every chunk predicted so far that covers the step, weighted exp(-m i) with i = 0
the oldest (m = `ENSEMBLE_DECAY`), instead of one chunk open loop. The checkpoint carries everything:
the representation, the encoder checkpoints' paths and hashes (checked here), the
gripper command and the normalisation buffers.
"""

from __future__ import annotations

import pathlib
from typing import TYPE_CHECKING

import numpy as np
import torch

from pipelines.errors import PipelineError
from pipelines.models.registry import CheckpointError, file_hash, load_checkpoint
from pipelines.representations import RepresentationSpec, family_encoder, vector
from pipelines.sim.task import CHUNK, ActionChunk

if TYPE_CHECKING:
    from pipelines.encoders import PerceptionOutput
    from pipelines.sim.env import PandaTaskEnv


ENSEMBLE_DECAY = 0.01
"""ACT's weight decay m over chunk age in temporal ensembling (small: near-uniform)."""
ENSEMBLE_REPLAN = 2
"""Default steps between queries of `bc-ensemble`."""


class BCController:
    """Runs a BC checkpoint.

    Args:
        path: The policy checkpoint (model "bc").
        replan: Steps between queries (default: the checkpoint's, else the chunk length;
            `ENSEMBLE_REPLAN` when ensembling).
        ensemble: Temporal ensembling of overlapping chunks instead of open-loop chunks.

    Raises:
        CheckpointError: Not a BC checkpoint, or its encoder checkpoints changed.
    """

    def __init__(self, path: pathlib.Path, *, replan: int | None = None, ensemble: bool = False) -> None:
        self.model, payload = load_checkpoint(path, expect="bc")
        extra = payload.get("extra") or {}
        try:
            self.spec = RepresentationSpec.from_checkpoint(extra["representation"])
            self.camera = str(extra["camera"])
            self.gripper = float(extra["gripper"])
        except (KeyError, TypeError) as err:
            raise CheckpointError(f"{path}: BC checkpoint lacks its representation facts ({err})") from None
        checkpoints = {k: pathlib.Path(v) for k, v in (extra.get("encoder_checkpoints") or {}).items()}
        for name, digest in (extra.get("encoder_hashes") or {}).items():
            source = checkpoints.get(name)
            if source is not None and source.is_file() and file_hash(source) != digest:
                raise CheckpointError(f"{path}: encoder checkpoint {source} changed since the policy was trained")
        backbone = extra.get("backbone")
        self.encoder_model = family_encoder(self.spec, self.camera, checkpoints=checkpoints,
                                            backbone=pathlib.Path(backbone) if backbone else None)
        self._passes = ("depth",) if self.spec.family == "solv" else ()  # the SOLV binder starts from depth
        self.ensemble = ensemble
        default = ENSEMBLE_REPLAN if ensemble else extra.get("replan") or self.model.config.chunk
        self.replan = int(replan or default)
        kind = "bc-ensemble" if ensemble else "bc"
        self.name = f"{kind}:{extra.get('label') or path}" + (f"@{self.replan}" if ensemble else "")
        self.encoder = self.encoder_model.name
        self._plan: np.ndarray | None = None
        self._k = 0
        self._chunks: list[tuple[int, np.ndarray]] = []  # ensembling: (first step, plan)
        self._t = 0

    def reset(self, env: PandaTaskEnv) -> None:
        self._plan, self._k, self._chunks, self._t = None, 0, [], 0

    def _predict(self, env: PandaTaskEnv) -> tuple[np.ndarray, PerceptionOutput | None]:
        frames = env.frames(passes=self._passes) if self.spec.family != "proprio" else ()
        frame = next((f for f in frames if f.camera == self.camera), None)
        if frame is None and self.spec.family != "proprio":
            raise PipelineError(f"the policy sees camera {self.camera!r}, which the task does not render")
        encoded = self.encoder_model(frame)  # type: ignore[arg-type]
        rep = torch.from_numpy(vector(self.spec, encoded))[None]
        joints = torch.from_numpy(env.physics.joint_pos()[:7].astype(np.float32))[None]
        return self.model(rep, joints)[0].numpy().astype(float), encoded.output

    def _ensembled(self, env: PandaTaskEnv) -> tuple[ActionChunk, PerceptionOutput | None]:
        t, outputs = self._t, None
        self._t += 1
        if t % self.replan == 0 or not self._chunks:
            plan, outputs = self._predict(env)
            self._chunks.append((t, plan))
        self._chunks = [(s, p) for s, p in self._chunks if t - s < len(p)]
        weights = np.exp(-ENSEMBLE_DECAY * np.arange(len(self._chunks)))  # oldest first
        now = np.stack([p[t - s] for s, p in self._chunks])
        target = (weights[:, None] * now).sum(axis=0) / weights.sum()
        start, newest = self._chunks[-1]
        future = newest[np.minimum(np.arange(t - start, t - start + CHUNK), len(newest) - 1)].copy()
        future[0] = target
        return ActionChunk(np.concatenate([target, [self.gripper]]), future), outputs

    @torch.no_grad()
    def act(self, env: PandaTaskEnv) -> tuple[ActionChunk, PerceptionOutput | None]:
        if self.ensemble:
            return self._ensembled(env)
        outputs = None
        if self._plan is None or self._k >= min(self.replan, len(self._plan)):
            self._plan, outputs = self._predict(env)
            self._k = 0
        k = self._k
        self._k += 1
        future = self._plan[np.minimum(np.arange(k, k + CHUNK), len(self._plan) - 1)]
        return ActionChunk(np.concatenate([future[0], [self.gripper]]), future), outputs
