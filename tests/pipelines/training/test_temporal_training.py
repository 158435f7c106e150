"""Temporal binder and OAcE trained on a committed fixture's frames, over the shipped slot model."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from analysis.training_runs import read_training_run
from pipelines.datasets import load_frames
from pipelines.encoders import DEFAULTS
from pipelines.models.registry import load_checkpoint
from pipelines.models.temporal import OAcEConfig, TemporalBinderConfig
from pipelines.training.common import LoopConfig
from pipelines.training.temporal import bound_slots, clip_index, train_oace, train_temporal_binder

RUN = Path(__file__).resolve().parents[3] / "recordings" / "pour_perception"


def test_binder_and_oace_train_on_recorded_clips(tmp_path: Path) -> None:
    frames = load_frames([RUN], "close")
    clips = clip_index(frames, 3)
    assert len(clips) == len(frames) - 2 and np.all(np.diff(frames.step[clips], axis=1) == 1)
    spatial, _ = load_checkpoint(DEFAULTS["slots"], expect="slots")
    train, val = frames.subset(frames.step < 45), frames.subset(frames.step >= 45)
    history = train_temporal_binder(spatial, train, val, config=TemporalBinderConfig(frames=3),
                                    loop=LoopConfig(epochs=2, batch_size=8, warmup=5), out=tmp_path / "binder.pt")
    assert len(history) == 2 and history[-1]["train/loss"] < history[0]["train/loss"]
    assert history[0]["val/spatial_loss"] == history[-1]["val/spatial_loss"] > 0  # the frozen spatial binder's own
    facts, rows = read_training_run(tmp_path / "binder.train.mcap")
    assert facts["clips"] == 43 and len(rows) == 2
    binder, _ = load_checkpoint(tmp_path / "binder.pt", expect="temporal_binder")
    x, y = bound_slots(spatial, binder, train)
    vx, vy = bound_slots(spatial, binder, val)
    assert x.shape == y.shape == (43, 8, 128)
    oace = train_oace(x, y, vx, vy, config=OAcEConfig(), loop=LoopConfig(epochs=2, batch_size=18, warmup=5),
                      out=tmp_path / "oace.pt", data_hash="test")
    assert oace[-1]["val/loss"] < oace[-1]["val/identity_loss"]  # OAcE learned more than copying its input
