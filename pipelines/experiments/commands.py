"""`rolldeck experiment NAME`: one subcommand per study pipeline."""

from __future__ import annotations

from typing import Any


def register(subparsers: Any) -> None:
    """Adds `experiment` and its studies."""
    from pipelines.experiments import bc_pour, vae_objects

    parser = subparsers.add_parser("experiment", help="run a study end to end (record, train, evaluate, report)")
    sub = parser.add_subparsers(dest="experiment", metavar="EXPERIMENT", parser_class=type(parser))
    sub.required = True
    bc_pour.register(sub)
    vae_objects.register(sub)
