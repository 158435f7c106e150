"""The per-step numbers of an episode the viewer charts, read once when it is loaded.

Reward and its terms come from the recorded steps; affordances and latents are what the
replay lookups return at each step (`latest`: what a policy acting every few steps saw,
as the camera panels show it); the segmentation figures are the report's own
(`analysis.episode_eval.segmentation_section`: grouped ids, the report's time tolerance),
never scored again here, so the viewer and the report show one number per concept.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from analysis.episode_eval import segmentation_section
from analysis.replay import Episode
from recorder.records import AFFORDANCES

HEADLINE = "object_fg_ari"
"""The report's headline segmentation key (objects only, true ids >= 3)."""
HEADLINE_LABEL = "object FG-ARI"
"""How the report's tables head it."""
MERGED_HEADLINE = "merged_object_fg_ari"
"""The headline for the slots merged as the policy merges them (the report's merged table)."""


@dataclasses.dataclass
class EpisodeSeries:
    """Per-step numbers of one episode, aligned to its steps.

    Attributes:
        steps: (N,) step positions 0..N-1.
        times_s: (N,) simulation time of every step, seconds.
        reward: (N,) reward.
        terms: Reward term name -> (N,) values (e.g. "spheres_in_target").
        affordances: Slot id -> (N, 5) probabilities (NaN before the first prediction).
        latents: Latent name -> (N, L) posterior means (NaN before the first one).
        segmentation: The report's `segmentation` section (means of `SEG_KEYS` and their
            per-frame `series`), or None without slot masks.
        frame_steps: (F,) the step each of the section's scored frames was recorded at.
        first_events: Event kind (the text before ":", e.g. "sphere_in_target") -> the first
            step it happened at (the viewer aligns episodes on it).
    """

    steps: np.ndarray
    times_s: np.ndarray
    reward: np.ndarray
    terms: dict[str, np.ndarray]
    affordances: dict[int, np.ndarray]
    latents: dict[str, np.ndarray]
    segmentation: dict[str, Any] | None = None
    frame_steps: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, np.int64))
    first_events: dict[str, int] = dataclasses.field(default_factory=dict)

    def figure(self, key: str = HEADLINE) -> float | None:
        """The report's episode mean of a segmentation key, or None without slots or frames."""
        if self.segmentation is None:
            return None
        value = float(self.segmentation[key])
        return value if np.isfinite(value) else None

    def per_step(self, key: str) -> np.ndarray:
        """(N,) the report's per-frame `key` at the steps its frames were recorded, NaN elsewhere."""
        out = np.full(len(self.steps), np.nan)
        if self.segmentation is not None:
            out[self.frame_steps] = np.asarray(self.segmentation["series"][key], np.float64)
        return out

    @classmethod
    def from_episode(cls, ep: Episode) -> EpisodeSeries:
        """Reads every step and perception output of an episode once."""
        times = ep.step_times()
        n = len(times)
        reward = np.zeros(n)
        terms: dict[str, np.ndarray] = {}
        first_events: dict[str, int] = {}
        for i, step in enumerate(ep.steps()):
            if i >= n:
                break
            reward[i] = step.reward
            for event in step.events:
                first_events.setdefault(event.split(":", 1)[0], i)
            for name, value in step.reward_terms.items():
                terms.setdefault(name, np.full(n, np.nan))[i] = value
        affordances: dict[int, np.ndarray] = {}
        latents: dict[str, np.ndarray] = {}
        names = ep.latent_names()
        for i in range(n):
            pred = ep.affordances(step=i, latest=True)
            if pred is not None:
                for row, sid in enumerate(np.asarray(pred.slot_ids).tolist()):
                    probs = affordances.setdefault(int(sid), np.full((n, len(AFFORDANCES)), np.nan))
                    probs[i] = pred.probabilities[row]
            for name in names:
                lat = ep.latent(name, step=i, latest=True)
                if lat is not None:
                    latents.setdefault(name, np.full((n, len(lat.mean)), np.nan))[i] = lat.mean
        segmentation = segmentation_section(ep)
        frame_steps = np.zeros(0, np.int64)
        if segmentation is not None:
            # the section's times are the slot sets' own (ns / 1e9); each sits on its step
            t_ns = np.rint(np.asarray(segmentation["series"]["t"], np.float64) * 1e9)
            frame_steps = np.searchsorted(times, t_ns.astype(np.int64), side="right") - 1
        return cls(
            steps=np.arange(n, dtype=np.float64),
            times_s=times.astype(np.float64) / 1e9,
            reward=reward,
            terms=terms,
            affordances=affordances,
            latents=latents,
            segmentation=segmentation,
            frame_steps=np.clip(frame_steps, 0, max(n - 1, 0)),
            first_events=first_events,
        )

    def segmentation_series(self) -> dict[str, np.ndarray]:
        """The segmentation chart's series: the headline first (the cursor sits on it), then
        FG-ARI and the headline of the merged slots."""
        return {key: self.per_step(key) for key in (HEADLINE, "fg_ari", MERGED_HEADLINE)}
