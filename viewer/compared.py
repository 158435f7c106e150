"""Up to three episodes compared with the main one (A) on one synchronised timeline.

Each compared episode is a pane of its own (scene nodes and camera panels, side by side in
the Cameras folder). In the 3D scene it is drawn either as a *ghost* over A (its robot and
objects semi-transparent, one colour per slot: orange, blue, purple) or *beside* A (a whole
scene shifted along +y). The timeline is A's: a compared episode shows the step aligned
with A's, either the same step or the same offset from an event both episodes had (the
first step of an event kind, e.g. "sphere_in_target": the first sphere poured).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from viewer.episode_view import GHOST_COLOURS
from viewer.pane import EpisodePane

SLOTS = len(GHOST_COLOURS)
"""Episodes that can be compared with A at once (four on screen in all)."""
LAYOUTS: tuple[str, ...] = ("ghost", "beside")
STEP_ALIGN = "step"
"""The alignment option "same step"; every other option names an event kind."""

Opener = Callable[[str, str, "tuple[int, int, int] | None"], EpisodePane]
"""Opens a catalog key under a scene root, as a ghost of a colour (None: whole scene)."""


class ComparedPanes:
    """The compared episodes, their layout and their alignment with A.

    Args:
        opener: Opens a pane (`ViewerApp._open`).
    """

    def __init__(self, opener: Opener) -> None:
        self._open = opener
        self.panes: list[EpisodePane | None] = [None] * SLOTS
        self.layout = LAYOUTS[0]
        self.align = STEP_ALIGN
        self._opened = 0  # each pane gets its own scene root, so a new one never shares names

    def shown(self) -> list[tuple[int, EpisodePane]]:
        """(slot, pane) of every compared episode, in slot order."""
        return [(k, p) for k, p in enumerate(self.panes) if p is not None]

    def keys(self) -> list[str | None]:
        """The catalog key in each slot (None: empty)."""
        return [None if p is None else p.key for p in self.panes]

    def set(self, slot: int, key: str | None, a: EpisodePane | None) -> None:
        """Opens `key` in a slot (None empties it), placed for the current layout."""
        pane = None if key is None else self._open_slot(slot, key)
        old, self.panes[slot] = self.panes[slot], pane
        if old is not None:
            old.remove()
        if a is not None:
            self.place(a)

    def _open_slot(self, slot: int, key: str) -> EpisodePane:
        ghost = GHOST_COLOURS[slot] if self.layout == "ghost" else None
        self._opened += 1
        return self._open(key, f"/cmp{slot}_{self._opened}", ghost)

    def set_layout(self, layout: str, a: EpisodePane | None) -> None:
        """Switches ghost/beside: reopens every compared episode drawn the new way."""
        if layout not in LAYOUTS:
            raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")
        if layout == self.layout:
            return
        self.layout = layout
        for slot, key in enumerate(self.keys()):
            if key is not None:
                self.set(slot, key, a)

    def place(self, a: EpisodePane) -> None:
        """Puts every compared scene over A (ghosts) or beside it, one after another."""
        for n, (_, pane) in enumerate(self.shown(), start=1):
            if self.layout == "ghost":
                pane.view.place((0.0, 0.0, 0.0))
            else:
                dy = a.beside()[1]
                pane.view.place((0.0, dy * n, 0.0))

    def extent_y(self, a: EpisodePane) -> float:
        """How far along +y the compared scenes reach beyond A (0 for ghosts)."""
        if self.layout == "ghost" or not self.shown():
            return 0.0
        return a.beside()[1] * len(self.shown())

    def events(self, a: EpisodePane | None) -> list[str]:
        """Event kinds A and every compared episode had: what they can be aligned on."""
        panes = [p for _, p in self.shown()] + ([a] if a is not None else [])
        if not panes:
            return []
        common = set(panes[0].series.first_events)
        for p in panes[1:]:
            common &= set(p.series.first_events)
        return sorted(common)

    def offset(self, a: EpisodePane, pane: EpisodePane) -> int:
        """Steps to add to A's step to get the compared episode's aligned step."""
        if self.align == STEP_ALIGN:
            return 0
        ea = a.series.first_events.get(self.align)
        ex = pane.series.first_events.get(self.align)
        return 0 if ea is None or ex is None else ex - ea

    def aligned_step(self, a: EpisodePane, pane: EpisodePane, step: int) -> int:
        """The compared episode's step shown at A's `step` (clamped to its episode)."""
        return int(min(max(step + self.offset(a, pane), 0), pane.num_steps - 1))

    def aligned(self, a: EpisodePane, pane: EpisodePane, values: np.ndarray) -> np.ndarray:
        """A compared episode's per-step values on A's steps (NaN where it has none)."""
        n = len(a.series.steps)
        idx = np.arange(n) + self.offset(a, pane)
        ok = (idx >= 0) & (idx < len(values))
        out = np.full(n, np.nan)
        out[ok] = np.asarray(values, np.float64)[idx[ok]]
        return out

    def show(self, a: EpisodePane, step: int) -> None:
        """Shows every compared episode at the step aligned with A's."""
        for _, pane in self.shown():
            pane.view.show(self.aligned_step(a, pane, step))

    def close(self) -> None:
        """Closes every compared episode's file (the server is stopping)."""
        for _, pane in self.shown():
            pane.close()
