"""The `Sink` protocol: what every episode output format (MCAP, Rerun) implements.

The recording loop talks only to a Sink; only sink modules import `mcap` or `rerun`.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from recorder.records import (
    AffordancePrediction,
    BodyPoses,
    CameraFrame,
    EpisodeSummary,
    Latent,
    SlotSet,
    Step,
)


@runtime_checkable
class Sink(Protocol):
    """An episode output. Used as a context manager; `close()` is safe to call twice.

    The episode's fixed facts (EpisodeInfo, SceneBundle) are given to the sink's
    constructor, which writes them (its `begin`).
    """

    def write_step(self, step: Step, poses: BodyPoses, frames: tuple[CameraFrame, ...]) -> None:
        """Writes one step: state, body poses and every camera's frame, at `step.sim_time_ns`."""
        ...

    def write_slots(self, sim_time_ns: int, record: SlotSet, *, variant: str | None = None) -> None:
        """Writes a slot set at a simulation time (of a slot variant, e.g. "temporal", if given)."""
        ...

    def write_affordances(self, sim_time_ns: int, record: AffordancePrediction, *, variant: str | None = None) -> None:
        """Writes affordance predictions at a simulation time (of a slot variant's slots if given)."""
        ...

    def write_latent(self, sim_time_ns: int, record: Latent) -> None:
        """Writes a latent at a simulation time."""
        ...

    def finish(self, summary: EpisodeSummary) -> None:
        """Writes the episode summary and closes the episode as complete."""
        ...

    def close(self) -> None:
        """Closes the sink; without `finish` the episode stays visibly incomplete."""
        ...
