"""The viewer application: a viser server with the episode browser, timeline, panels and plots.

`ViewerApp` is a context manager; `close()` is safe to call twice. It binds 127.0.0.1
unless told otherwise, answers only requests that name it and carry its token
(`viewer.access`; `url` has the token) and only ever opens the episode files of the runs it
was given. Recorded strings reach the page escaped (`viewer.markup`).
The parts: episode panes (`viewer.pane`: A, and up to three compared with it on one
timeline, `viewer.compared`), the GUI controls and
their wiring (`viewer.controls`), the charts (`viewer.plots.PlotPanel`), the connected
browsers (`viewer.clients`), report links (`viewer.links`) and the episode table
(`viewer.table`, SQL filters off viser's threads). Episode state is shared by every
connected browser (one researcher, one screen).
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Sequence

import numpy as np
import viser

from recorder.closing import Closing
from viewer.catalog import Catalog
from viewer.clients import Clients
from viewer.compared import STEP_ALIGN, ComparedPanes
from viewer.controls import NONE, SPEEDS, ViewerControls
from viewer.episode_view import GHOST_NAMES, IMAGE_MODES, EpisodeView
from viewer.errors import EpisodeSelectionError
from viewer.links import link_target
from viewer.pane import EpisodePane
from viewer.plots import PlotPanel
from viewer.series import EpisodeSeries
from viewer.serving import check_port_free, start_server, viewer_url
from viewer.status import status_markdown
from viewer.table import EpisodeTable
from viewer.throttle import Trailing

__all__ = ["SPEEDS", "ViewerApp", "check_port_free"]

SLOW_INTERVAL_S = 0.4
"""Chart cursors and frustum textures follow the timeline at most this often (plus once
after it stops): each chart resends all its data to move its marker."""


class ViewerApp(Closing):
    """Serves the given runs in a browser.

    Args:
        runs: Run folders to serve (nothing else is listed or opened).
        host: Interface to bind; 127.0.0.1 keeps it on this machine.
        port: TCP port (0 picks a free one).
        episode: Episode to open first (index, file name/stem or "run/stem").
        time_s: Simulation time to jump to, seconds.
        step: Step to jump to (exclusive with `time_s`).
        token: Require the token `url` carries (False: `--no-token`, for scripts; Host and
            Origin are checked either way).

    Raises:
        PortInUseError: The port is taken.
        ViserInternalsChanged: viser changed so that requests cannot be checked.
        EpisodeSelectionError: `episode`/`time_s` name nothing.
        PathNotFoundError, NotARunError: A run folder is not usable.
    """

    def __init__(
        self,
        runs: Sequence[str | os.PathLike[str]],
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        episode: str | None = None,
        time_s: float | None = None,
        step: int | None = None,
        token: bool = True,
    ) -> None:
        self.catalog = Catalog(runs)
        first = self.catalog.select(episode)
        self._lock = threading.RLock()
        self._closed = False
        self._playing = False
        self._pane_a: EpisodePane | None = None
        self.compared = ComparedPanes(self._open)
        self.server, self.access = start_server(host, port, token=token)
        self.port = self.server.get_port()
        self.host = host
        self.clients = Clients(self.server)
        self._slow = Trailing(SLOW_INTERVAL_S, self._send_slow)
        self.controls = ViewerControls(self.server.gui)
        self.table = EpisodeTable(self.catalog, self.controls, lambda: self.a_key)
        self.plots = PlotPanel(self.server.gui, self.controls.plots_folder, lambda: self.current_step)
        self.refresh_table()
        self.controls.connect(self)
        self.server.scene.add_frame("/world_axes", axes_length=0.25, axes_radius=0.006)
        # viser's default environment map is PMREM-filtered in the browser before the first
        # frame: ~9 s in software WebGL (SwiftShader). A hemisphere light gives the same look.
        self.server.scene.configure_environment_map(None)
        self.server.scene.add_light_hemisphere("/lights/hemisphere", sky_color=(255, 255, 255),
                                               ground_color=(160, 150, 140), intensity=2.5)
        self.load(first.key)
        if time_s is not None:
            step = self.step_at_time(time_s)
        if step is not None:
            self.set_step(step)
        self._player = threading.Thread(target=self._play_loop, name="rolldeck-play", daemon=True)
        self._player.start()
        self.clients.listen(self.open_link)

    # ------------------------------------------------------------------ what is shown

    @property
    def a(self) -> EpisodeView | None:
        """The main episode's view (None only while the first one opens)."""
        return None if self._pane_a is None else self._pane_a.view

    @property
    def _pane_b(self) -> EpisodePane | None:
        shown = self.compared.shown()
        return shown[0][1] if shown else None

    @property
    def b(self) -> EpisodeView | None:
        """The first compared episode's view, or None."""
        return None if self._pane_b is None else self._pane_b.view

    @property
    def views(self) -> list[EpisodeView]:
        """Every episode on screen: A first, then the compared ones in slot order."""
        a = [] if self.a is None else [self.a]
        return a + [p.view for _, p in self.compared.shown()]

    @property
    def a_key(self) -> str | None:
        """Catalog key of the main episode."""
        return None if self._pane_a is None else self._pane_a.key

    @property
    def b_key(self) -> str | None:
        """Catalog key of the first compared episode, or None."""
        return None if self._pane_b is None else self._pane_b.key

    @property
    def series_a(self) -> EpisodeSeries | None:
        """The main episode's per-step series."""
        return None if self._pane_a is None else self._pane_a.series

    @property
    def series_b(self) -> EpisodeSeries | None:
        """The first compared episode's per-step series, or None."""
        return None if self._pane_b is None else self._pane_b.series

    @property
    def current_step(self) -> int:
        """The step the timeline is at."""
        return int(self.controls.slider.value)

    # ------------------------------------------------------------------ browser table

    def _keys(self) -> list[str]:
        return [e.key for e in self.catalog.entries if e.loadable]

    def refresh_table(self, client: viser.ClientHandle | None = None) -> None:
        """Redraws the episode table and the pickers after a filter or sort change.

        A SQL filter runs off the caller's thread (`viewer.table`); why one is refused
        goes to `client`, the browser that typed it, only.
        """
        self.table.refresh(client)

    def pick(self, key: str) -> None:
        """The episode dropdown chose `key`: opens it as A unless it is already shown."""
        if self._pane_a is not None and key != self.a_key and key in self._keys():
            self.load(key)

    def pick_compare(self, key: str | None, slot: int = 0) -> None:
        """A compare dropdown chose `key` (None: empty that slot)."""
        if key != self.compared.keys()[slot]:
            self.compare(key, slot=slot)

    # ------------------------------------------------------------------ episodes

    def step_at_time(self, time_s: float) -> int:
        """The step of episode A nearest a simulation time (seconds)."""
        assert self._pane_a is not None
        times = self._pane_a.series.times_s
        if time_s < 0 or time_s > float(times[-1]) + 1e-9:
            raise EpisodeSelectionError(
                f"--time {time_s:g}: outside the episode (0..{times[-1]:g} s)"
            )
        return int(np.argmin(np.abs(times - time_s)))

    def _open(self, key: str, root: str, ghost: tuple[int, int, int] | None = None) -> EpisodePane:
        return EpisodePane.open(
            self.server,
            self.catalog,
            self.catalog.get(key),
            folder=self.controls.cameras_folder,
            root=root,
            ghost=ghost,
        )

    def load(self, key: str) -> None:
        """Opens an episode as A (replacing the current one) and frames it."""
        c = self.controls
        with self._lock:
            self._playing = False
            if self._pane_a is not None:
                self._pane_a.remove()
                self._pane_a = None
            pane = self._pane_a = self._open(key, "/a")
            pane.view.set_mode(c.mode.value if c.mode.value in self._modes() else "rgb")
            if pane.series.segmentation is not None:
                self.catalog.set_segmentation(key, pane.series.segmentation)
                self.refresh_table()
            c.episode_pick.value = key
            self.compared.place(pane)
            self._refresh_align()
            self._rebuild_plots()
            c.slider.value = 0
            c.slider.max = max(pane.num_steps - 1, 1)
            self._frame_camera()
            self._refresh_status()
            pane.view.show(0)
            self.compared.show(pane, 0)
            self._update_cursor(0)

    def compare(self, key: str | None, *, slot: int = 0) -> None:
        """Shows an episode with A on A's timeline in compare slot `slot` (None empties it)."""
        with self._lock:
            self.compared.set(slot, key, self._pane_a)
            # set after the swap: the dropdown's callback then sees nothing to do
            self.controls.compare_picks[slot].value = key or NONE
            self._after_compare_change()

    def set_layout(self, layout: str) -> None:
        """Draws the compared episodes as ghosts over A or as scenes beside it."""
        with self._lock:
            self.compared.set_layout(layout, self._pane_a)
            self.controls.layout.value = layout
            self._after_compare_change()

    def set_align(self, align: str) -> None:
        """Aligns the compared episodes on the same step or on an event's first step."""
        with self._lock:
            if align not in (STEP_ALIGN, *self.compared.events(self._pane_a)):
                raise EpisodeSelectionError(f"align: no event {align!r} in every episode shown")
            self.compared.align = align
            self.controls.align.value = align
            self._rebuild_plots()
            if self._pane_a is not None:
                self.compared.show(self._pane_a, self.current_step)

    def _refresh_align(self) -> None:
        events = self.compared.events(self._pane_a)
        self.controls.align.options = (STEP_ALIGN, *events)
        if self.compared.align not in events:
            self.compared.align = STEP_ALIGN
        self.controls.align.value = self.compared.align

    def _after_compare_change(self) -> None:
        mode = self.a.mode if self.a is not None else "rgb"
        for _, pane in self.compared.shown():
            if pane.view.mode != mode:
                pane.view.set_mode(mode)
        self._refresh_align()
        if self._pane_a is not None:
            self.compared.show(self._pane_a, self.current_step)
        self._rebuild_plots()
        self._frame_camera()
        self._refresh_status()

    def _modes(self) -> tuple[str, ...]:
        has_slots = self.a is not None and self.a.has_slots
        return tuple(m for m in IMAGE_MODES if m != "slots" or has_slots)

    def _refresh_status(self) -> None:
        assert self._pane_a is not None
        self.controls.mode.options = self._modes()
        self.controls.status.content = status_markdown(self._pane_a, self.compared)

    def _rebuild_plots(self) -> None:
        a = self._pane_a
        assert a is not None
        others = {f"{pane.key} ({list(GHOST_NAMES.values())[slot]})": self.compared.aligned(a, pane, pane.series.reward)
                  for slot, pane in self.compared.shown()}  # fmt: skip
        self.plots.rebuild(a.series, others)

    def _frame_camera(self) -> None:
        """Points the view at the robot and objects (of both episodes when comparing)."""
        assert self._pane_a is not None
        lo, hi = self._pane_a.view.meshes.focus
        center = (lo + hi) / 2
        extent = float(np.linalg.norm(hi - lo))
        shift = self.compared.extent_y(self._pane_a)
        center[1] += shift / 2
        extent += shift
        position = center + np.array([0.7, -0.55, 0.45]) * max(extent, 0.3)
        self.clients.point_cameras(center, position)

    # ------------------------------------------------------------------ timeline

    def set_step(self, step: int) -> None:
        """Moves the timeline: poses the scene(s) and updates every panel and plot."""
        with self._lock:
            if self.a is None:
                return
            step = min(max(int(step), 0), self.a.num_steps - 1)
            if int(self.controls.slider.value) != step:
                self.controls.slider.value = step  # re-enters through the slider callback
                return
            self.a.show(step)
            if self._pane_a is not None:
                self.compared.show(self._pane_a, step)
            self._update_cursor(step)

    def step_by(self, delta: int) -> None:
        """Moves the timeline `delta` steps (clamped)."""
        self.set_step(self.current_step + delta)

    def set_playing(self, playing: bool) -> None:
        """Starts or pauses playback."""
        self._playing = playing

    def _update_cursor(self, step: int) -> None:
        assert self.series_a is not None
        self.controls.time_text.value = f"{self.series_a.times_s[step]:.2f} s  (step {step})"
        self._slow()

    def _send_slow(self) -> None:
        """The rate-limited part of a step: chart cursors (each resends its chart's data)
        and frustum textures, for the step the timeline is at now."""
        with self._lock:
            if self._closed:
                return
            self.plots.set_cursor(self.current_step)
            for view in self.views:
                view.show_textures()

    def flush(self) -> None:
        """Sends a rate-limited update that is still pending (tests; `viewer.throttle`)."""
        self._slow.flush()

    def set_mode(self, mode: str) -> None:
        """Switches the camera panels between rgb, segmentation, depth and slots."""
        with self._lock:
            for view in self.views:
                view.set_mode(mode)

    def _play_loop(self) -> None:
        while not self._closed:
            hz = 10.0
            if self.a is not None:
                hz = self.a.ep.info.control_hz * self.controls.speed_factor
            time.sleep(1.0 / max(hz, 0.5))
            if self._playing and self.a is not None:
                nxt = self.current_step + 1
                if nxt >= self.a.num_steps:
                    self._playing = False
                else:
                    self.set_step(nxt)

    # ------------------------------------------------------------------ links

    def open_link(self, request_path: str) -> bool:
        """Opens the episode an `analysis.links` path names, if this viewer serves it."""
        target = link_target(self.catalog, request_path)
        if target is None:
            return False
        key, step = target
        if key != self.a_key:
            self.load(key)
        self.set_step(step)
        return True

    # ------------------------------------------------------------------ lifecycle

    @property
    def url(self) -> str:
        """Where a browser opens the viewer, with the token unless it was started without."""
        return viewer_url(self.host, self.access)

    def close(self) -> None:
        """Stops the server and closes every episode (safe to call twice)."""
        if self._closed:
            return
        self._closed = True
        self.table.close()
        self._slow.cancel()
        self.compared.close()
        if self._pane_a is not None:
            self._pane_a.close()
        self.server.stop()

