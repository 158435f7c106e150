"""One episode pane: an open episode's scene and panels (`EpisodeView`) with its series.

The viewer shows one pane (A) and, when comparing, up to three more (`viewer.compared`). A pane
is opened whole (file, scene, panels, the report's per-frame figures) or not at all.
"""

from __future__ import annotations

import viser

from analysis.replay import open_episode
from viewer.catalog import Catalog, EpisodeEntry
from viewer.episode_view import EpisodeView
from viewer.errors import EpisodeSelectionError
from viewer.series import EpisodeSeries

GAP_M = 0.4
"""Space between the scenes of A and B (metres along +y)."""


class EpisodePane:
    """An episode on screen: its key, its view and its per-step series.

    Args:
        key: The catalog key ("run/stem").
        view: The episode's scene nodes and panels (owns the open episode).
        series: Its per-step numbers.
    """

    def __init__(self, key: str, view: EpisodeView, series: EpisodeSeries) -> None:
        self.key = key
        self.view = view
        self.series = series

    @classmethod
    def open(
        cls,
        server: viser.ViserServer,
        catalog: Catalog,
        entry: EpisodeEntry,
        *,
        folder: viser.GuiFolderHandle,
        root: str,
        ghost: tuple[int, int, int] | None = None,
    ) -> EpisodePane:
        """Opens a catalog entry's episode under scene root `root`, panels in `folder`
        (drawn as a ghost of colour `ghost` over another episode, if given).

        Raises:
            EpisodeSelectionError: The file is not one of the catalog's (never opened).
        """
        if not catalog.allows(entry.path):  # only the given runs are ever opened
            raise EpisodeSelectionError(f"{entry.path}: not among the given runs")
        # Each chunk's CRC is checked as it is read, and the plot series read every chunk
        # now; the whole-file CRC pass on top (~8 ms per 18 MB) would check the same bytes.
        ep = open_episode(entry.path, verify="chunks")
        try:
            with folder:
                view = EpisodeView(server, ep, server.gui, root=root, ghost=ghost)
            return cls(entry.key, view, EpisodeSeries.from_episode(ep))
        except BaseException:
            ep.close()
            raise

    @property
    def num_steps(self) -> int:
        """Number of recorded steps."""
        return self.view.num_steps

    @property
    def width_y(self) -> float:
        """Extent of the scene along y (metres): how far a pane beside it is shifted."""
        lo, hi = self.view.meshes.bounds
        return float(hi[1] - lo[1])

    def beside(self) -> tuple[float, float, float]:
        """Where a second pane goes: beside this one along +y."""
        return (0.0, self.width_y + GAP_M, 0.0)

    def remove(self) -> None:
        """Removes the pane's nodes and panels and closes its episode."""
        self.view.remove()

    def close(self) -> None:
        """Closes the episode file (when the server is stopping)."""
        self.view.ep.close()
