"""A trained behaviour-cloning policy as a controller (`--policy bc:<checkpoint.pt>`).

Every `replan` steps (10: the whole chunk) it encodes its camera's current frame with the
frozen encoder the policy was trained on, predicts the next 10 joint targets from the
representation and the joint angles, and follows them; the encoder's outputs (slot sets,
affordances, latents) are recorded at those steps. The checkpoint carries everything:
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
from pipelines.representations import FamilyEncoder, RepresentationSpec, vector
from pipelines.sim.task import CHUNK, ActionChunk

if TYPE_CHECKING:
    from pipelines.encoders import PerceptionOutput
    from pipelines.sim.env import PandaTaskEnv


class BCController:
    """Runs a BC checkpoint.

    Args:
        path: The policy checkpoint (model "bc").
        replan: Steps between queries (default: the checkpoint's, else the chunk length).

    Raises:
        CheckpointError: Not a BC checkpoint, or its encoder checkpoints changed.
    """

    def __init__(self, path: pathlib.Path, *, replan: int | None = None) -> None:
        self.model, payload = load_checkpoint(path, expect="bc")
        extra = payload.get("extra") or {}
        try:
            self.spec = RepresentationSpec(**extra["representation"])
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
        self.encoder_model = FamilyEncoder(self.spec.family, self.camera, checkpoints=checkpoints,
                                           backbone=pathlib.Path(backbone) if backbone else None)
        self.replan = int(replan or extra.get("replan") or self.model.config.chunk)
        self.name = f"bc:{extra.get('label') or path}"
        self.encoder = self.encoder_model.name
        self._plan: np.ndarray | None = None
        self._k = 0

    def reset(self, env: PandaTaskEnv) -> None:
        self._plan, self._k = None, 0

    @torch.no_grad()
    def act(self, env: PandaTaskEnv) -> tuple[ActionChunk, PerceptionOutput | None]:
        outputs = None
        if self._plan is None or self._k >= min(self.replan, len(self._plan)):
            frames = env.frames(passes=()) if self.spec.family != "proprio" else ()
            frame = next((f for f in frames if f.camera == self.camera), None)
            if frame is None and self.spec.family != "proprio":
                raise PipelineError(f"the policy sees camera {self.camera!r}, which the task does not render")
            encoded = self.encoder_model(frame)  # type: ignore[arg-type]
            rep = torch.from_numpy(vector(self.spec, encoded))[None]
            joints = torch.from_numpy(env.physics.joint_pos()[:7].astype(np.float32))[None]
            self._plan = self.model(rep, joints)[0].numpy().astype(float)
            self._k, outputs = 0, encoded.output
        k = self._k
        self._k += 1
        future = self._plan[np.minimum(np.arange(k, k + CHUNK), len(self._plan) - 1)]
        return ActionChunk(np.concatenate([future[0], [self.gripper]]), future), outputs
