"""Time-series of an episode (reward, perception outputs) and uPlot charts that follow the cursor.

`EpisodeSeries` reads every per-step number once when an episode is loaded, so scrubbing
only moves each chart's cursor marker (one extra series, NaN except at the current step).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
import viser
import viser.uplot

from analysis.replay import Episode
from recorder.records import AFFORDANCES
from viewer.overlay import SLOT_PALETTE

_HEX = ["#" + "".join(f"{int(c):02x}" for c in rgb) for rgb in SLOT_PALETTE]


@dataclasses.dataclass
class EpisodeSeries:
    """Per-step numbers of one episode, aligned to its steps.

    Attributes:
        steps: (N,) step positions 0..N-1.
        times_s: (N,) simulation time of every step, seconds.
        reward: (N,) reward.
        terms: Reward term name -> (N,) values (e.g. "spheres_in_target").
        affordances: Slot id -> (N, 5) probabilities (NaN where not predicted).
        latents: Latent name -> (N, L) posterior means (NaN where not recorded).
        fg_ari: (N,) foreground ARI of the slot masks against the true segmentation
            (robot and objects; `analysis.metrics`), or None without slots.
    """

    steps: np.ndarray
    times_s: np.ndarray
    reward: np.ndarray
    terms: dict[str, np.ndarray]
    affordances: dict[int, np.ndarray]
    latents: dict[str, np.ndarray]
    fg_ari: np.ndarray | None = None

    @property
    def mean_fg_ari(self) -> float | None:
        """Mean FG-ARI over the frames where it is defined, or None."""
        if self.fg_ari is None or not np.isfinite(self.fg_ari).any():
            return None
        return float(np.nanmean(self.fg_ari))

    @classmethod
    def from_episode(cls, ep: Episode) -> EpisodeSeries:
        """Reads every step (and any perception output) of an episode once."""
        times = ep.step_times()
        n = len(times)
        reward = np.zeros(n)
        terms: dict[str, np.ndarray] = {}
        for i, step in enumerate(ep.steps()):
            if i >= n:
                break
            reward[i] = step.reward
            for name, value in step.reward_terms.items():
                terms.setdefault(name, np.full(n, np.nan))[i] = value
        affordances: dict[int, np.ndarray] = {}
        for t, pred in ep.iter_affordances():
            i = _step_of(times, t)
            for row, sid in enumerate(np.asarray(pred.slot_ids).tolist()):
                affordances.setdefault(int(sid), np.full((n, len(AFFORDANCES)), np.nan))[i] = (
                    pred.probabilities[row]
                )
        latents: dict[str, np.ndarray] = {}
        for name in ep.latent_names():
            for t, lat in ep.iter_latents(name):
                arr = latents.setdefault(name, np.full((n, len(lat.mean)), np.nan))
                arr[_step_of(times, t)] = lat.mean
        return cls(
            fg_ari=_fg_ari(ep, times),
            steps=np.arange(n, dtype=np.float64),
            times_s=times.astype(np.float64) / 1e9,
            reward=reward,
            terms=terms,
            affordances=affordances,
            latents=latents,
        )


def _fg_ari(ep: Episode, times: np.ndarray) -> np.ndarray | None:
    """Per-step FG-ARI of the recorded slot masks (NaN where undefined), or None."""
    from analysis.metrics.segmentation import ROBOT_INCLUSIVE_MIN_ID, segmentation_scores

    out: np.ndarray | None = None
    for t, slots in ep.iter_slots():
        if out is None:
            out = np.full(len(times), np.nan)
        seg = ep.frame(slots.camera, time_ns=t).segmentation
        if seg is None or not (seg >= ROBOT_INCLUSIVE_MIN_ID).any():
            continue
        out[_step_of(times, t)] = segmentation_scores(seg, slots.masks)["fg_ari"]
    return out


def _step_of(times: np.ndarray, t: int) -> int:
    i = int(np.searchsorted(times, t))
    if i == len(times) or (i > 0 and t - times[i - 1] <= times[i] - t):
        i -= 1
    return max(i, 0)


class CursorPlot:
    """A uPlot chart of several series over steps, with a marker at the current step.

    Args:
        gui: Where to add the chart (server or folder GUI API).
        title: Chart title.
        x: (N,) x values (steps).
        series: Label -> (N,) values; the first is the one the marker sits on.
        height: Chart height in pixels.
    """

    def __init__(
        self,
        gui: viser.GuiApi,
        title: str,
        x: np.ndarray,
        series: dict[str, np.ndarray],
        *,
        height: int = 150,
    ) -> None:
        self._x = x.astype(np.float64)
        self._labels = list(series)
        self._values = [np.asarray(v, np.float64) for v in series.values()]
        self._step = 0
        cfg: list[viser.uplot.Series] = [viser.uplot.Series(label="step")]
        for k, label in enumerate(self._labels):
            cfg.append(viser.uplot.Series(label=label, stroke=_HEX[k % len(_HEX)], width=2))
        cfg.append(
            viser.uplot.Series(
                label="now",
                stroke="#111111",
                width=0,
                points=viser.uplot.Series_Points(show=True, size=9, fill="#111111"),
            )
        )
        self.handle = gui.add_uplot(
            self._data(0),
            tuple(cfg),
            title=title,
            height=height,
            scales={"x": viser.uplot.Scale(time=False, auto=True)},
        )

    def _data(self, step: int) -> tuple[np.ndarray, ...]:
        marker = np.full(len(self._x), np.nan)
        if 0 <= step < len(self._x) and self._values:
            marker[step] = self._values[0][step]
        return (self._x, *self._values, marker)

    def set_cursor(self, step: int) -> None:
        """Moves the marker to a step (sends only when it moved)."""
        if step != self._step:
            self._step = step
            self.handle.data = self._data(step)

    def remove(self) -> None:
        """Removes the chart from the GUI."""
        self.handle.remove()


def reward_series(
    a: EpisodeSeries, b: EpisodeSeries | None = None, *, b_label: str = "B"
) -> dict[str, np.ndarray]:
    """The reward chart's series: reward, its terms, and B's reward (padded) when comparing."""
    out = {"reward": a.reward}
    for name, values in sorted(a.terms.items()):
        out[name] = values
    if b is not None:
        padded = np.full(len(a.reward), np.nan)
        m = min(len(a.reward), len(b.reward))
        padded[:m] = b.reward[:m]
        out[f"reward ({b_label})"] = padded
    return out


def affordance_series(probs: np.ndarray) -> dict[str, np.ndarray]:
    """(N, 5) probabilities -> one series per affordance name."""
    return {name: probs[:, i] for i, name in enumerate(AFFORDANCES)}


def latent_series(means: np.ndarray, *, max_dims: int = 12) -> dict[str, np.ndarray]:
    """(N, L) latent means -> one series per dimension (the first `max_dims`)."""
    return {f"z{i}": means[:, i] for i in range(min(means.shape[1], max_dims))}


def slot_choices(series: EpisodeSeries) -> Sequence[str]:
    """Dropdown options of the affordance chart, "slot 0", "slot 1", ..."""
    return [f"slot {k}" for k in sorted(series.affordances)]
