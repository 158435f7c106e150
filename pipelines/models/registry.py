"""Models by name, and checkpoints: weights + config + the hash of the data they saw.

A checkpoint is one `torch.save` file: {"format", "version", "model", "config",
"state_dict", "data_hash", "epoch", "optimizer", "history"}. `load_checkpoint` refuses a
file of another model or whose tensors don't fit, with one clear line.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import pathlib
from typing import Any

import torch
from torch import nn

from pipelines.models.affordance import AffordanceConfig, AffordanceHead
from pipelines.models.bc import BCConfig, BCPolicy
from pipelines.models.slot_attention import SlotAutoencoder, SlotConfig
from pipelines.models.temporal import OAcE, OAcEConfig, TemporalBinder, TemporalBinderConfig
from pipelines.models.torch_files import CheckpointError as CheckpointError
from pipelines.models.torch_files import load_tensors, save_tensors
from pipelines.models.transition import LatentTransition, TransitionConfig
from pipelines.models.vae import MLPVAE, ConvVAE, ConvVAEConfig, MLPVAEConfig

CHECKPOINT_FORMAT = "rolldeck-checkpoint"
CHECKPOINT_VERSION = 1

MODELS: dict[str, tuple[type[nn.Module], type[Any]]] = {
    "slots": (SlotAutoencoder, SlotConfig),
    "affordance": (AffordanceHead, AffordanceConfig),
    "mlp_vae": (MLPVAE, MLPVAEConfig),
    "conv_vae": (ConvVAE, ConvVAEConfig),
    "bc": (BCPolicy, BCConfig),
    "transition": (LatentTransition, TransitionConfig),
    "temporal_binder": (TemporalBinder, TemporalBinderConfig),
    "oace": (OAcE, OAcEConfig),
}
"""Model name -> (module class, config dataclass)."""


def make_model(name: str, config: dict[str, Any] | None = None) -> nn.Module:
    """Builds model `name` from a config dict (fields of its config dataclass).

    Raises:
        ValueError: Unknown model name or config field.
    """
    try:
        cls, config_cls = MODELS[name]
    except KeyError:
        raise ValueError(f"unknown model {name!r} (known: {', '.join(MODELS)})") from None
    fields = {f.name for f in dataclasses.fields(config_cls)}
    unknown = sorted(set(config or {}) - fields)
    if unknown:
        raise ValueError(f"unknown {name} config field(s): {', '.join(unknown)}")
    return cls(config_cls(**(config or {})))


def model_name(model: nn.Module) -> str:
    """The registry name of a model instance."""
    for name, (cls, _) in MODELS.items():
        if type(model) is cls:
            return name
    raise ValueError(f"{type(model).__name__} is not a registered model")


def save_checkpoint(
    path: str | os.PathLike[str],
    model: nn.Module,
    *,
    data_hash: str,
    epoch: int = 0,
    optimizer: torch.optim.Optimizer | None = None,
    history: list[dict[str, float]] | None = None,
    extra: dict[str, Any] | None = None,
) -> pathlib.Path:
    """Writes a checkpoint atomically (`save_tensors`: temp file + rename) and returns its path."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "model": model_name(model),
        "config": dataclasses.asdict(model.config),  # type: ignore[arg-type]
        "state_dict": model.state_dict(),
        "data_hash": data_hash,
        "epoch": epoch,
        "optimizer": None if optimizer is None else optimizer.state_dict(),
        "history": history or [],
        "extra": extra or {},
    }
    return save_tensors(path, payload)


def read_checkpoint(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Reads a checkpoint's payload (no model built).

    Raises:
        CheckpointError: Missing, unreadable or not a rolldeck checkpoint.
    """
    path = pathlib.Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    payload = load_tensors(path, what="checkpoint")
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not a rolldeck checkpoint")
    if payload.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(f"{path}: checkpoint version {payload.get('version')!r} is not {CHECKPOINT_VERSION}")
    return payload


def load_checkpoint(
    path: str | os.PathLike[str], *, expect: str | None = None
) -> tuple[nn.Module, dict[str, Any]]:
    """Builds the checkpoint's model with its weights; returns (model in eval mode, payload).

    Args:
        path: The checkpoint file.
        expect: Required model name, or None for any.

    Raises:
        CheckpointError: Missing or bad file, another model than `expect`, or tensors that
            don't fit the model its config describes.
    """
    payload = read_checkpoint(path)
    name = payload.get("model")
    if expect is not None and name != expect:
        raise CheckpointError(f"{path}: a {name!r} checkpoint, expected a {expect!r} one")
    try:
        model = make_model(str(name), payload.get("config"))
        model.load_state_dict(payload["state_dict"])
    except (ValueError, RuntimeError, KeyError, TypeError) as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise CheckpointError(f"{path}: weights don't fit a {name!r} model: {first}") from err
    return model.eval(), payload


def file_hash(path: str | os.PathLike[str]) -> str:
    """sha256 of a file, hex (for run manifests)."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def strip_checkpoint(src: str | os.PathLike[str], dst: str | os.PathLike[str]) -> pathlib.Path:
    """Copies a checkpoint without its optimizer state (for shipping; it can't resume)."""
    payload = read_checkpoint(src)
    payload["optimizer"] = None
    return save_tensors(dst, payload)


if __name__ == "__main__":  # python -m pipelines.models.registry strip SRC DST
    import sys

    if len(sys.argv) != 4 or sys.argv[1] != "strip":
        sys.exit("usage: python -m pipelines.models.registry strip SRC DST")
    try:
        print(strip_checkpoint(sys.argv[2], sys.argv[3]))
    except CheckpointError as err:
        sys.exit(f"error: {err}")
