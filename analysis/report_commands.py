"""Parsers of `report`, `compare`, `regress` and `ls`; handlers import their modules lazily.

Registered from `analysis.commands.register`, so `rolldeck --help` and unrelated
subcommands never import matplotlib, scipy or pyarrow.
"""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Callable
from pathlib import Path
from typing import Any


def _lazy(module: str, name: str) -> Callable[[argparse.Namespace], int]:
    def handler(args: argparse.Namespace) -> int:
        return int(getattr(importlib.import_module(module), name)(args))

    return handler


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from err
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def add_eval_flags(p: argparse.ArgumentParser) -> None:
    """Flags shared by report and compare (how episodes are evaluated)."""
    p.add_argument("--workers", type=_positive, default=1, help="worker processes (default 1)")
    p.add_argument("--ray", metavar="ADDRESS", default=None,
                   help="evaluate on a Ray cluster (e.g. auto, ray://host:10001); needs rolldeck[ray]")  # fmt: skip
    p.add_argument(
        "--segmentation",
        choices=("auto", "require", "off"),
        default="auto",
        help="perception metrics when recorded (auto), demand slot masks (require), or skip (off)",
    )
    p.add_argument("--tune-thresholds", type=float, metavar="VAL_FRACTION", default=None,
                   help="tune affordance thresholds on the first VAL_FRACTION of each run's episodes")  # fmt: skip
    p.add_argument("--latent-camera", default=None, help="camera of VAE reconstruction targets")
    p.add_argument("--no-grouping", action="store_true",
                   help="score every sphere as its own object (default: the spheres are one)")  # fmt: skip
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def register(subparsers: Any) -> None:
    """Adds report, compare, regress and ls (each sets `handler(args) -> int`)."""
    p = subparsers.add_parser("report", help="metrics.json + self-contained report.html of runs")
    p.add_argument("runs", nargs="+", type=Path, help="run folders (or folders holding runs)")
    p.add_argument("-o", "--out", type=Path, required=True, help="output folder")
    add_eval_flags(p)
    p.add_argument("--worst", type=int, default=8, help="thumbnails per kind of bad frame")
    p.add_argument("--training", nargs="*", type=Path, default=[], metavar="TRAIN_MCAP",
                   help="training runs (*.train.mcap or folders) whose curves to plot")  # fmt: skip
    p.set_defaults(handler=_lazy("analysis.report", "run_report"))

    p = subparsers.add_parser("compare", help="two runs (or groups of seed runs) side by side")
    p.add_argument("a", type=Path, help="run folder, folder of seed runs, or metrics.json")
    p.add_argument("b", type=Path, help="the same for the other side")
    p.add_argument("--json", action="store_true", help="print JSON")
    add_eval_flags(p)
    p.set_defaults(handler=_lazy("analysis.compare", "run_compare"))

    p = subparsers.add_parser(
        "regress", help="recompute fixture metrics, compare with golden files"
    )
    p.add_argument("paths", nargs="*", type=Path, default=[Path("recordings")],
                   help="fixture run folders or folders holding them (default recordings/)")  # fmt: skip
    p.add_argument("--update", action="store_true", help="write golden files from the current code")
    p.add_argument("--workers", type=_positive, default=1, help="worker processes")
    p.set_defaults(handler=_lazy("analysis.regress", "run_regress"))

    p = subparsers.add_parser("ls", help="list and filter episodes (catalog from MCAP summaries)")
    p.add_argument("runs", nargs="+", type=Path, help="run folders (or folders holding runs)")
    p.add_argument("--where", default=None, help='filter, e.g. "success and reward < 50"')
    p.add_argument("--columns", default=None, help="comma-separated columns to show")
    p.add_argument("--json", action="store_true", help="print JSON rows")
    p.add_argument("--no-cache", action="store_true", help="neither read nor write catalog.parquet")
    p.set_defaults(handler=_lazy("analysis.catalog", "run_ls"))
