"""uPlot charts that follow the timeline cursor, and the plot panel of the episode(s) shown.

The numbers come from `viewer.series.EpisodeSeries` (read once per episode), so scrubbing
only moves each chart's cursor marker (one extra series, NaN except at the current step).

The y range is sent with the chart, from the finite values: uPlot seeds a series' range with
its first non-null value, and NaN is not null to it, so a series starting with NaN (the
marker once it has left step 0, an affordance before the first prediction) makes an
auto-ranged y scale NaN and blanks the chart, for every browser shown the data after that.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import viser
import viser.uplot

from recorder.records import AFFORDANCES
from viewer.markup import plain_text
from viewer.overlay import SLOT_PALETTE
from viewer.series import HEADLINE_LABEL, EpisodeSeries

_HEX = ["#" + "".join(f"{int(c):02x}" for c in rgb) for rgb in SLOT_PALETTE]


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
            cfg.append(viser.uplot.Series(label=plain_text(label), stroke=_HEX[k % len(_HEX)], width=2))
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
            title=plain_text(title),
            height=height,
            scales=self._scales(),
        )

    @property
    def title(self) -> str:
        """The chart's title."""
        return self.handle.title

    @property
    def labels(self) -> list[str]:
        """The series' labels, in order (the marker sits on the first)."""
        return list(self._labels)

    def _scales(self) -> dict[str, viser.uplot.Scale]:
        """x auto-ranged; y fixed to the finite values' span, padded (see the module docstring)."""
        finite = np.concatenate([np.zeros(0), *(v[np.isfinite(v)] for v in self._values)])
        lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        pad = (hi - lo) * 0.05 if hi > lo else max(abs(hi), 1.0) * 0.05
        return {
            "x": viser.uplot.Scale(time=False, auto=True),
            "y": viser.uplot.Scale(auto=False, range=(lo - pad, hi + pad)),
        }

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

    def set_values(self, series: dict[str, np.ndarray], *, title: str | None = None) -> None:
        """Replaces the values of the chart's series (same labels, in order) and resends.

        Raises:
            ValueError: The labels differ from the chart's.
        """
        if list(series) != self._labels:
            raise ValueError(f"series labels must be {self._labels}, got {list(series)}")
        self._values = [np.asarray(v, np.float64) for v in series.values()]
        if title is not None:
            self.handle.title = plain_text(title)
        self.handle.scales = self._scales()
        self.handle.data = self._data(self._step)

    def remove(self) -> None:
        """Removes the chart from the GUI."""
        self.handle.remove()


def reward_series(
    a: EpisodeSeries, others: dict[str, np.ndarray] | None = None
) -> dict[str, np.ndarray]:
    """The reward chart's series: reward, its terms, and each compared episode's reward
    (already on A's steps, `viewer.compared.ComparedPanes.aligned`)."""
    out = {"reward": a.reward}
    for name, values in sorted(a.terms.items()):
        out[name] = values
    for label, values in (others or {}).items():
        out[f"reward {label}"] = values
    return out


def delta_series(a: EpisodeSeries, others: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The per-step reward difference of each compared episode from A (NaN where it has none)."""
    return {f"{label} - A": values - a.reward for label, values in others.items()}


def affordance_series(probs: np.ndarray) -> dict[str, np.ndarray]:
    """(N, 5) probabilities -> one series per affordance name."""
    return {name: probs[:, i] for i, name in enumerate(AFFORDANCES)}


def latent_series(means: np.ndarray, *, max_dims: int = 12) -> dict[str, np.ndarray]:
    """(N, L) latent means -> one series per dimension (the first `max_dims`)."""
    return {f"z{i}": means[:, i] for i in range(min(means.shape[1], max_dims))}


def slot_choices(series: EpisodeSeries) -> Sequence[str]:
    """Dropdown options of the affordance chart, "slot 0", "slot 1", ..."""
    return [f"slot {k}" for k in sorted(series.affordances)]


class PlotPanel:
    """The charts of the shown episode: reward (with the compared ones'), their difference
    from A's, the report's
    segmentation figures per frame, affordances of a chosen slot, latent means.

    Args:
        gui: The server's GUI API (charts go into `folder`).
        folder: The "Plots" folder.
        current_step: Returns the step the timeline is at (for the slot dropdown).
    """

    def __init__(
        self, gui: viser.GuiApi, folder: viser.GuiFolderHandle, current_step: Callable[[], int]
    ) -> None:
        self._gui = gui
        self._folder = folder
        self._current_step = current_step
        self.plots: list[CursorPlot] = []
        self._extras: list[viser.GuiDropdownHandle[str]] = []

    @property
    def titles(self) -> list[str]:
        """Titles of the charts shown, top to bottom."""
        return [p.title for p in self.plots]

    def clear(self) -> None:
        """Removes every chart and its controls."""
        for plot in self.plots:
            plot.remove()
        for extra in self._extras:
            extra.remove()
        self.plots, self._extras = [], []

    def rebuild(self, a: EpisodeSeries, others: dict[str, np.ndarray] | None = None) -> None:
        """Replaces the charts with those of episode A, plus each compared episode's reward
        and its per-step difference from A's (`others`: label -> reward on A's steps)."""
        self.clear()
        gui = self._gui
        with self._folder:
            self.plots.append(CursorPlot(gui, "reward", a.steps, reward_series(a, others)))
            if others:
                self.plots.append(CursorPlot(gui, "reward difference from A", a.steps,
                                             delta_series(a, others)))  # fmt: skip
            if a.segmentation is not None:
                title = f"{HEADLINE_LABEL} per frame"
                self.plots.append(CursorPlot(gui, title, a.steps, a.segmentation_series()))
            if a.affordances:
                self._add_affordances(a)
            for name, means in sorted(a.latents.items()):
                self.plots.append(
                    CursorPlot(gui, f"latent {name} means", a.steps, latent_series(means))
                )

    def _add_affordances(self, a: EpisodeSeries) -> None:
        choices = slot_choices(a)
        pick = self._gui.add_dropdown("slot", choices, initial_value=choices[0])
        self._extras.append(pick)
        plot = CursorPlot(
            self._gui,
            f"affordances, {choices[0]}",
            a.steps,
            affordance_series(a.affordances[int(choices[0].split()[1])]),
        )
        self.plots.append(plot)

        @pick.on_update
        def _(_: viser.GuiEvent) -> None:
            k = int(pick.value.split()[1])
            plot.set_values(affordance_series(a.affordances[k]), title=f"affordances, {pick.value}")
            plot.set_cursor(self._current_step())

    def set_cursor(self, step: int) -> None:
        """Moves every chart's marker to a step."""
        for plot in self.plots:
            plot.set_cursor(step)
