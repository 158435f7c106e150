"""SOLV spatial binder segmentation on recorded act episodes, with and without the label-free
segment fixes (colour join of depth pieces, its hue variant, small-piece cleanup), side by side.

    python bench/solv_segmentation_bench.py CKPT RUN_DIR [--episodes FILE...] [--join 8] [--hue 8] [--min-piece 0.0125]

Scores every step's close-camera frame against the recorded true segmentation (object FG-ARI
over all frames and over 2+ object frames, mIoU, mBO; the robot scored apart). Session 13 used
it on the affordances video split's validation / test episodes and on 20 fresh episodes
(`rolldeck record --task act --episodes 20 --seed 47000 --camera close --resolution 64 --mesh collision`);
session 14 the hue join on 20 more (seed 48000).
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np
import torch
from rich.console import Console
from rich.table import Table

from analysis.metrics.segmentation import mean_best_overlap, segmentation_scores
from pipelines.datasets import load_frames
from pipelines.models.registry import load_checkpoint
from pipelines.training.slots import depth_conditioning, to_tensors


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint", type=Path)
    parser.add_argument("run", type=Path)
    parser.add_argument("--episodes", nargs="*", default=None, help="episode file names (default: all)")
    parser.add_argument("--join", type=float, default=8.0)
    parser.add_argument("--hue", type=float, default=8.0)
    parser.add_argument("--min-piece", type=float, default=0.0125)
    args = parser.parse_args()
    torch.set_num_threads(2)
    model, _ = load_checkpoint(args.checkpoint, expect="slots")
    model.eval()
    frames = load_frames([args.run], "close")
    if args.episodes:
        names = np.array([Path(frames.sources[e]).name for e in frames.episode])
        frames = frames.subset(np.isin(names, args.episodes))
    rgb, _, seg = to_tensors(frames, model.config.resolution, 2.0)
    trained = model.config
    settings = {"as the checkpoint says": trained,
                "no join, no cleanup": dataclasses.replace(trained, colour_join=0.0, hue_join=0.0, min_piece=0.0),
                "cleanup only": dataclasses.replace(trained, colour_join=0.0, hue_join=0.0, min_piece=args.min_piece),
                "join + cleanup": dataclasses.replace(trained, colour_join=args.join, hue_join=0.0, min_piece=args.min_piece),
                "join + hue join + cleanup": dataclasses.replace(trained, colour_join=args.join, hue_join=args.hue,
                                                                 min_piece=args.min_piece)}
    table = Table(title=f"{args.checkpoint.name} on {len(rgb)} frames of {args.run}")
    for col in ("setting", "object FG-ARI", "2+ objects", "mIoU", "mBO"):
        table.add_column(col, justify="left" if col == "setting" else "right")
    for name, config in settings.items():
        model.config = config
        segments = depth_conditioning(frames.depth, config, rgb)
        with torch.no_grad():
            masks = np.concatenate([model(rgb[i:i + 64], None if segments is None else segments[i:i + 64]).masks.numpy()
                                    for i in range(0, len(rgb), 64)])
        scores = [segmentation_scores(s, m) for s, m in zip(seg.numpy(), masks, strict=True)]
        mbo = np.nanmean([mean_best_overlap(s, m) for s, m in zip(seg.numpy(), masks, strict=True)])
        table.add_row(name, *(f"{np.nanmean([r[k] for r in scores]):.3f}" for k in ("object_fg_ari", "multi_object_fg_ari", "miou")),
                      f"{mbo:.3f}")
    Console().print(table)


if __name__ == "__main__":
    main()
