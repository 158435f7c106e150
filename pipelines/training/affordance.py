"""Training the affordance head: study A's Algorithm 3 pairs (slots matched to the
simulator's labelled objects by mask overlap) and the ACM's training loop."""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np
import torch

from pipelines.datasets import FrameSet
from pipelines.models.affordance import AffordanceConfig, AffordanceHead, affordance_loss
from pipelines.models.slot_attention import SlotAutoencoder
from pipelines.training.common import LoopConfig, train_loop
from pipelines.training.slots import to_tensors


@dataclasses.dataclass
class SlotPairs:
    """Training pairs of the affordance head: slot vectors and 0/1 targets.

    Attributes:
        slots: (P, D) slot vectors.
        targets: (P, 5) affordance targets.
        object_id: (P,) scoring id of the matched object, -1 for "no object" pairs.
        kind: (P,) object kind name ("" for no object).
        episode: (P,) episode index.
    """

    slots: np.ndarray
    targets: np.ndarray
    object_id: np.ndarray
    kind: np.ndarray
    episode: np.ndarray


@torch.no_grad()
def slot_pairs(model: SlotAutoencoder, frames: FrameSet, *, seed: int) -> SlotPairs:
    """Algorithm 3: per frame and object, the slot claiming most of the object's true pixels
    gets the object's 5-vector; one random slot that claims no object gets zeros."""
    rng = np.random.default_rng(seed)
    rgb, _, seg = to_tensors(frames, model.config.resolution, 2.0)
    out_slots, out_t, out_id, out_kind, out_ep = [], [], [], [], []
    for i in range(0, len(rgb), 64):
        out = model(rgb[i : i + 64])
        hard = out.masks.argmax(dim=1).numpy()  # (B, H, W)
        for b in range(len(hard)):
            f = i + b
            ep = int(frames.episode[f])
            taken = set()
            for obj in np.unique(seg[f].numpy()):
                if obj < 3 or int(obj) not in frames.affordances[ep]:
                    continue
                claims = np.bincount(hard[b][seg[f].numpy() == obj], minlength=model.config.num_slots)
                slot = int(claims.argmax())
                taken.add(slot)
                out_slots.append(out.slots[b, slot].numpy())
                out_t.append(frames.affordances[ep][int(obj)])
                out_id.append(int(obj))
                out_kind.append(frames.kinds[ep].get(int(obj), ""))
                out_ep.append(ep)
            free = [s for s in range(model.config.num_slots) if s not in taken]
            if taken and free:
                slot = int(rng.choice(free))
                out_slots.append(out.slots[b, slot].numpy())
                out_t.append(np.zeros(5, np.float32))
                out_id.append(-1)
                out_kind.append("")
                out_ep.append(ep)
    return SlotPairs(np.array(out_slots, np.float32), np.array(out_t, np.float32), np.array(out_id),
                     np.array(out_kind), np.array(out_ep))


def train_affordance(train: SlotPairs, val: SlotPairs, *, loop: LoopConfig, out: pathlib.Path,
                     data_hash: str, resume: pathlib.Path | None = None) -> list[dict[str, float]]:
    """Trains the ACM with Smooth-L1 (warm-up then exponential decay, as the study)."""
    torch.manual_seed(loop.seed)
    model = AffordanceHead(AffordanceConfig(slot_dim=train.slots.shape[1]))
    x, y = torch.from_numpy(train.slots), torch.from_numpy(train.targets)
    vx, vy = torch.from_numpy(val.slots), torch.from_numpy(val.targets)

    def step(idx: torch.Tensor) -> dict[str, torch.Tensor]:
        if len(idx) < 2:  # BatchNorm needs two samples
            idx = torch.cat([idx, idx])
        loss = affordance_loss(model(x[idx]), y[idx])
        return {"loss": loss}

    def evaluate() -> dict[str, float]:
        probs = model(vx).probabilities
        pred = (probs > 0.5).float()
        tp = (pred * vy).sum(0)
        precision = tp / pred.sum(0).clamp(min=1)
        recall = tp / vy.sum(0).clamp(min=1)
        f1 = 2 * precision * recall / (precision + recall).clamp(min=1e-9)
        return {"val/loss": float(affordance_loss(model(vx), vy)),
                "val/accuracy": float((pred == vy).float().mean()),
                "val/macro_f1": float(f1.mean())}

    meta = {"train_pairs": len(train.slots), "val_pairs": len(val.slots)}
    return train_loop(model, n_train=len(x), step_fn=step, eval_fn=evaluate, cfg=loop, out=out,
                      data_hash=data_hash, resume=resume, meta=meta)
