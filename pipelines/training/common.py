"""What every training loop shares: seeding, the epoch loop, curves, checkpoints, resume."""

from __future__ import annotations

import dataclasses
import math
import pathlib
import random
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
from torch import nn

from pipelines.errors import PipelineError
from pipelines.models.registry import load_checkpoint, model_name, save_checkpoint
from recorder.folder_lock import FolderLock
from recorder.training_run import TrainingRunWriter

console = Console(stderr=True)


def seed_everything(seed: int) -> torch.Generator:
    """Seeds python, numpy and torch; returns a torch generator for batch order."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    return torch.Generator().manual_seed(seed)


@dataclasses.dataclass
class LoopConfig:
    """Settings shared by the training commands.

    Attributes:
        epochs: Epochs to train (in total, counting those of a resumed checkpoint).
        batch_size: Frames per batch.
        lr: Peak learning rate (Adam), reached after `warmup` steps.
        warmup: Linear warm-up steps; then exponential decay to lr/10 over the run.
        seed: Seed of initialisation and batch order.
    """

    epochs: int = 10
    batch_size: int = 32
    lr: float = 4e-4
    warmup: int = 200
    seed: int = 0

    def __post_init__(self) -> None:
        if self.epochs < 1:
            raise ValueError(f"epochs must be >= 1, got {self.epochs}")
        if self.batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {self.batch_size}")
        if not self.lr > 0:
            raise ValueError(f"lr must be > 0, got {self.lr}")


def lr_at(step: int, total: int, cfg: LoopConfig) -> float:
    """Warm-up then exponential decay (to lr/10 at the last step)."""
    if step < cfg.warmup:
        return cfg.lr * (step + 1) / cfg.warmup
    frac = (step - cfg.warmup) / max(total - cfg.warmup, 1)
    return cfg.lr * math.exp(math.log(0.1) * min(frac, 1.0))


def train_loop(
    model: nn.Module,
    *,
    n_train: int,
    step_fn: Callable[[torch.Tensor], dict[str, torch.Tensor]],
    eval_fn: Callable[[], dict[str, float]],
    cfg: LoopConfig,
    out: pathlib.Path,
    data_hash: str,
    resume: pathlib.Path | None = None,
    meta: dict[str, Any] | None = None,
    quiet: bool = False,
) -> list[dict[str, float]]:
    """Runs the epochs; writes the checkpoint after each and the curves as a training run.

    Args:
        model: The model to train (moved to train mode here).
        n_train: Number of training examples (batches index into 0..n_train-1).
        step_fn: Batch indices -> losses dict with a "loss" entry to minimise.
        eval_fn: Returns validation metrics (keys like "val/loss").
        cfg: Loop settings.
        out: Checkpoint path; the curves go to `<out stem>.train.mcap`.
        data_hash: Hash of the training data (stored in the checkpoint).
        resume: A checkpoint of the same model to continue from.
        meta: Extra facts for the checkpoint and the training run.
        quiet: No progress bar and no per-epoch lines (many small trainings at once).

    Returns:
        The per-epoch history.

    Raises:
        FolderLockedError: Another process is training into `out` (its lock,
            `.<name>.rolldeck.lock` beside it, is held while this runs).
        OSError: The checkpoint or the training log cannot be written (named; the log's
            unfinished file is removed, the last checkpoint stays whole).
    """
    out.parent.mkdir(parents=True, exist_ok=True)
    with FolderLock.of_output(out):
        generator = seed_everything(cfg.seed)
        optimizer = torch.optim.Adam(model.parameters(), lr=cfg.lr)
        history: list[dict[str, float]] = []
        start_epoch = 0
        if resume is not None:
            loaded, payload = load_checkpoint(resume, expect=model_name(model))
            model.load_state_dict(loaded.state_dict())
            if payload.get("optimizer"):
                optimizer.load_state_dict(payload["optimizer"])
            history = list(payload.get("history", []))
            start_epoch = int(payload.get("epoch", 0))
            for _ in range(start_epoch):  # replay the generator so batch order continues
                torch.randperm(n_train, generator=generator)
        steps_per_epoch = max(1, math.ceil(n_train / cfg.batch_size))
        total = steps_per_epoch * cfg.epochs
        run_path = out.with_name(out.stem + ".train.mcap")
        _replace_unfinished_log(run_path, start_epoch, quiet=quiet)
        facts = {"model": model_name(model), "config": dataclasses.asdict(model.config),  # type: ignore[arg-type]
                 "data_hash": data_hash, "loop": dataclasses.asdict(cfg), **(meta or {})}
        with TrainingRunWriter(run_path, facts) as log, Progress(
            TextColumn("[bold]train {task.fields[name]}"), BarColumn(), MofNCompleteColumn(),
            TextColumn("epoch {task.fields[epoch]} loss {task.fields[loss]}"), TimeRemainingColumn(),
            console=console, disable=quiet,
        ) as progress:
            for row in history:
                log.log(int(row["epoch"]), {k: v for k, v in row.items() if k != "epoch"})
            bar = progress.add_task("", total=total, completed=start_epoch * steps_per_epoch,
                                    name=model_name(model), epoch=start_epoch, loss="-")
            for epoch in range(start_epoch, cfg.epochs):
                model.train()
                order = torch.randperm(n_train, generator=generator)
                sums: dict[str, float] = {}
                for b in range(steps_per_epoch):
                    step = epoch * steps_per_epoch + b
                    for group in optimizer.param_groups:
                        group["lr"] = lr_at(step, total, cfg)
                    losses = step_fn(order[b * cfg.batch_size : (b + 1) * cfg.batch_size])
                    optimizer.zero_grad(set_to_none=True)
                    losses["loss"].backward()
                    torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
                    optimizer.step()
                    for key, value in losses.items():
                        sums[key] = sums.get(key, 0.0) + float(value.detach())
                    progress.update(bar, advance=1, epoch=epoch + 1, loss=f"{float(losses['loss'].detach()):.4f}")
                model.eval()
                with torch.no_grad():
                    row = {f"train/{k}": v / steps_per_epoch for k, v in sums.items()}
                    row.update(eval_fn())
                row["epoch"] = float(epoch + 1)
                history.append(row)
                log.log(epoch + 1, {k: v for k, v in row.items() if k != "epoch"})
                _save(out, model, data_hash=data_hash, epoch=epoch + 1, optimizer=optimizer,
                      history=history, extra=meta)
                if not quiet:
                    console.print("epoch " + str(epoch + 1) + ": " + ", ".join(
                        f"{k} {v:.4f}" for k, v in row.items() if k != "epoch"))
            log.finish()
        return history


def _save(out: pathlib.Path, model: nn.Module, **payload: Any) -> None:
    """`save_checkpoint`, its write errors naming `out` (a checkpoint already there is kept
    whole: the write goes to a temporary file first)."""
    try:
        save_checkpoint(out, model, **payload)
    except OSError as err:
        if err.filename is not None:
            raise
        raise OSError(err.errno, err.strerror, str(out)) from err
    except RuntimeError as err:  # torch's zip writer reports a failed write as a RuntimeError
        reason = (str(err).strip().splitlines() or ["write failed"])[-1]
        raise PipelineError(f"{out}: the checkpoint could not be written ({reason}); {out.name} was "
                            f"not replaced") from err


def _replace_unfinished_log(run_path: pathlib.Path, start_epoch: int, *, quiet: bool) -> None:
    """Says what becomes of a killed run's `.train.mcap.partial`: it is replaced by the new
    log, which starts with the epochs the checkpoint holds (the ones after it are trained again)."""
    from analysis.errors import AnalysisError
    from analysis.training_runs import read_training_run

    partial = run_path.with_name(run_path.name + ".partial")
    if not partial.exists() or quiet:
        return
    try:
        logged = f"{len(read_training_run(partial)[1])} epoch(s) logged"
    except AnalysisError:
        logged = "unreadable"
    kept = f"the checkpoint's {start_epoch} epoch(s) are logged again" if start_epoch else "training starts over"
    console.print(f"replacing the unfinished training log {partial} ({logged}): {kept}", soft_wrap=True)
