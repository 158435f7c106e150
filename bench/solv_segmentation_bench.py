"""SOLV spatial binder segmentation on recorded act episodes, with and without the label-free
segment fixes (colour join of depth pieces, its hue variant, small-piece cleanup), side by side.

    python bench/solv_segmentation_bench.py CKPT RUN_DIR [RUN_DIR...] [--episodes FILE...] [--join 8] [--hue 8] [--min-piece 0.0125]

Scores every step's close-camera frame against the recorded true segmentation (object FG-ARI
over all frames, with a 95% interval from resampling whole episodes, and over 2+ object
frames, mIoU, mBO; the robot scored apart); several runs are pooled, `--episodes` keeping
only those of the first run (a split's test part). It was used on the affordances video
split's validation / test episodes and on 20 fresh episodes
(`rolldeck record --task act --episodes 20 --seed 47000 --camera close --resolution 64 --mesh collision`),
and for the hue join on 20 more (seed 48000); those sets are recorded as used for selection.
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
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--episodes", nargs="*", default=None, help="episode file names of the first run (default: all)")
    parser.add_argument("--join", type=float, default=8.0)
    parser.add_argument("--hue", type=float, default=8.0)
    parser.add_argument("--min-piece", type=float, default=0.0125)
    args = parser.parse_args()
    torch.set_num_threads(2)
    model, _ = load_checkpoint(args.checkpoint, expect="slots")
    model.eval()
    frames = load_frames(args.runs, "close")
    if args.episodes:
        first = args.runs[0].resolve()
        keep = [Path(s).parent.resolve() != first or Path(s).name in args.episodes for s in frames.sources]
        frames = frames.subset(np.asarray(keep)[frames.episode])
    rgb, _, seg = to_tensors(frames, model.config.resolution, 2.0)
    trained = model.config
    settings = {"as the checkpoint says": trained,
                "no join, no cleanup": dataclasses.replace(trained, colour_join=0.0, hue_join=0.0, min_piece=0.0),
                "cleanup only": dataclasses.replace(trained, colour_join=0.0, hue_join=0.0, min_piece=args.min_piece),
                "join + cleanup": dataclasses.replace(trained, colour_join=args.join, hue_join=0.0, min_piece=args.min_piece),
                "join + hue join + cleanup": dataclasses.replace(trained, colour_join=args.join, hue_join=args.hue,
                                                                 min_piece=args.min_piece)}
    episode = frames.episode
    table = Table(title=f"{args.checkpoint.name} on {len(rgb)} frames, {len(np.unique(episode))} episodes of "
                        f"{', '.join(map(str, args.runs))}")
    for col in ("setting", "object FG-ARI", "95% (episodes)", "2+ objects", "mIoU", "mBO"):
        table.add_column(col, justify="left" if col == "setting" else "right")
    for name, config in settings.items():
        model.config = config
        segments = depth_conditioning(frames.depth, config, rgb)
        with torch.no_grad():
            masks = np.concatenate([model(rgb[i:i + 64], None if segments is None else segments[i:i + 64]).masks.numpy()
                                    for i in range(0, len(rgb), 64)])
        scores = [segmentation_scores(s, m) for s, m in zip(seg.numpy(), masks, strict=True)]
        mbo = np.nanmean([mean_best_overlap(s, m) for s, m in zip(seg.numpy(), masks, strict=True)])
        object_ari = np.array([r["object_fg_ari"] for r in scores])
        low, high = _episode_interval(object_ari, episode)
        table.add_row(name, f"{np.nanmean(object_ari):.3f}", f"[{low:.3f}, {high:.3f}]",
                      *(f"{np.nanmean([r[k] for r in scores]):.3f}" for k in ("multi_object_fg_ari", "miou")), f"{mbo:.3f}")
    Console().print(table)


def _episode_interval(values: np.ndarray, episode: np.ndarray, draws: int = 2000) -> tuple[float, float]:
    """95% percentile interval of the frame mean, resampling whole episodes (frames of one
    episode are not independent)."""
    ids = np.unique(episode)
    by = [values[episode == e] for e in ids]
    rng = np.random.default_rng(0)
    means = [np.nanmean(np.concatenate([by[i] for i in rng.integers(0, len(ids), len(ids))])) for _ in range(draws)]
    low, high = np.percentile(means, [2.5, 97.5])
    return float(low), float(high)


if __name__ == "__main__":
    main()
