"""The viewer application: a viser server with the episode browser, timeline, panels and plots.

`ViewerApp` is a context manager; `close()` is safe to call twice. All state is shared by
every connected browser (one researcher, one screen). It binds 127.0.0.1 unless told
otherwise and only ever opens the episode files of the runs it was given.
"""

from __future__ import annotations

import errno
import os
import socket
import threading
import time
from collections.abc import Sequence
from types import TracebackType

import numpy as np
import viser

from analysis.links import parse_episode_path
from analysis.replay import open_episode
from viewer.catalog import SORT_KEYS, Catalog, EpisodeEntry, markdown_table
from viewer.episode_view import IMAGE_MODES, EpisodeView
from viewer.errors import EpisodeSelectionError, PortInUseError
from viewer.plots import (
    CursorPlot,
    EpisodeSeries,
    affordance_series,
    latent_series,
    reward_series,
    slot_choices,
)

SPEEDS: tuple[str, ...] = ("0.25x", "0.5x", "1x", "2x", "4x", "8x")
_NONE = "(none)"


def check_port_free(host: str, port: int) -> None:
    """Raises PortInUseError if `host:port` cannot be bound (viser would silently move on)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as sock:
        try:
            sock.bind((host, port))
        except OSError as err:
            if err.errno in (errno.EADDRINUSE, errno.EACCES):
                raise PortInUseError(
                    f"port {port} on {host} is already in use; stop the other server or pass --port"
                ) from err
            raise


class ViewerApp:
    """Serves the given runs in a browser.

    Args:
        runs: Run folders to serve (nothing else is listed or opened).
        host: Interface to bind; 127.0.0.1 keeps it on this machine.
        port: TCP port (0 picks a free one).
        episode: Episode to open first (index, file name/stem or "run/stem").
        time_s: Simulation time to jump to, seconds.
        step: Step to jump to (exclusive with `time_s`).

    Raises:
        PortInUseError: The port is taken.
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
    ) -> None:
        self.catalog = Catalog(runs)
        first = self.catalog.select(episode)
        if port != 0:
            check_port_free(host, port)
        self._lock = threading.RLock()
        self._closed = False
        self._playing = False
        self.server = viser.ViserServer(host=host, port=port, label="rolldeck", verbose=False)
        if port != 0 and self.server.get_port() != port:
            self.server.stop()
            raise PortInUseError(f"port {port} on {host} is already in use; pass --port")
        self.port = self.server.get_port()
        self.host = host
        self.a: EpisodeView | None = None
        self.b: EpisodeView | None = None
        self.b_key: str | None = None
        self.series_a: EpisodeSeries | None = None
        self.series_b: EpisodeSeries | None = None
        self._plots: list[CursorPlot] = []
        self._plot_extras: list[viser.GuiDropdownHandle[str]] = []
        self._build_gui()
        self.server.scene.add_frame("/world_axes", axes_length=0.25, axes_radius=0.006)
        self.load(first.key)
        if time_s is not None:
            step = self.step_at_time(time_s)
        if step is not None:
            self.set_step(step)
        self._player = threading.Thread(target=self._play_loop, name="rolldeck-play", daemon=True)
        self._player.start()
        self.server.on_client_connect(self._on_connect)

    # ------------------------------------------------------------------ GUI

    def _build_gui(self) -> None:
        gui = self.server.gui
        gui.configure_theme(control_width="large", dark_mode=False)
        with gui.add_folder("Timeline"):
            self.slider = gui.add_slider("step", min=0, max=1, step=1, initial_value=0)
            self.time_text = gui.add_text("time", initial_value="0.00 s", disabled=True)
            self.play_buttons = gui.add_button_group(
                "playback", ("◀ step", "play", "pause", "step ▶")
            )
            self.speed = gui.add_dropdown("speed", SPEEDS, initial_value="1x")
        with gui.add_folder("Episodes"):
            self.filter_text = gui.add_text("filter", initial_value="")
            self.sort = gui.add_dropdown("sort by", SORT_KEYS, initial_value="episode")
            self.descending = gui.add_checkbox("descending", initial_value=False)
            self.episode_pick = gui.add_dropdown("episode", ("-",))
            self.compare_pick = gui.add_dropdown("compare with", (_NONE,))
            self.table = gui.add_markdown("")
        with gui.add_folder("Images"):
            self.mode = gui.add_button_group("image", IMAGE_MODES)
            self.status = gui.add_markdown("")
        self.cameras_folder = gui.add_folder("Cameras")
        self.plots_folder = gui.add_folder("Plots")
        self._refresh_table()

        @self.slider.on_update
        def _(_: viser.GuiEvent) -> None:
            self.set_step(int(self.slider.value))

        @self.play_buttons.on_click
        def _(event: viser.GuiEvent) -> None:
            value = self.play_buttons.value
            if value == "play":
                self._playing = True
            elif value == "pause":
                self._playing = False
            else:
                self._playing = False
                self.set_step(self.current_step + (1 if value.startswith("step") else -1))

        for handle in (self.filter_text, self.sort, self.descending):
            handle.on_update(lambda _: self._refresh_table())

        @self.episode_pick.on_update
        def _(_: viser.GuiEvent) -> None:
            key = self.episode_pick.value
            if self.a is not None and key != self.a_key and key in self._keys():
                self.load(key)

        @self.compare_pick.on_update
        def _(_: viser.GuiEvent) -> None:
            key = None if self.compare_pick.value == _NONE else self.compare_pick.value
            if key != self.b_key:
                self.compare(key)

        @self.mode.on_click
        def _(_: viser.GuiEvent) -> None:
            self.set_mode(self.mode.value)

    def _keys(self) -> list[str]:
        return [e.key for e in self.catalog.entries if e.loadable]

    def _refresh_table(self) -> None:
        rows = self.catalog.view(
            filter_text=self.filter_text.value,
            sort_key=self.sort.value,
            descending=self.descending.value,
        )
        self.table.content = markdown_table(rows)
        keys = [e.key for e in rows if e.loadable]
        current = getattr(self, "a_key", None)
        if current is not None and current not in keys:
            keys = [current, *keys]
        self.episode_pick.options = tuple(keys) or ("-",)
        self.compare_pick.options = (_NONE, *[k for k in self._keys()])

    # ------------------------------------------------------------------ episodes

    @property
    def current_step(self) -> int:
        """The step the timeline is at."""
        return int(self.slider.value)

    def step_at_time(self, time_s: float) -> int:
        """The step of episode A nearest a simulation time (seconds)."""
        assert self.series_a is not None
        if time_s < 0 or time_s > float(self.series_a.times_s[-1]) + 1e-9:
            raise EpisodeSelectionError(
                f"--time {time_s:g}: outside the episode (0..{self.series_a.times_s[-1]:g} s)"
            )
        return int(np.argmin(np.abs(self.series_a.times_s - time_s)))

    def _open_view(
        self, entry: EpisodeEntry, root: str, offset: tuple[float, float, float]
    ) -> EpisodeView:
        if not self.catalog.allows(entry.path):  # only the given runs are ever opened
            raise EpisodeSelectionError(f"{entry.path}: not among the given runs")
        ep = open_episode(entry.path)
        try:
            with self.cameras_folder:
                return EpisodeView(self.server, ep, self.server.gui, root=root, offset=offset)
        except BaseException:
            ep.close()
            raise

    def load(self, key: str) -> None:
        """Opens an episode as A (replacing the current one) and frames it."""
        entry = self.catalog.get(key)
        with self._lock:
            self._playing = False
            if self.a is not None:
                self.a.remove()
            self.a = self._open_view(entry, "/a", (0.0, 0.0, 0.0))
            self.a_key = key
            self.a.set_mode(self.mode.value if self.mode.value in self._modes() else "rgb")
            self.series_a = EpisodeSeries.from_episode(self.a.ep)
            if self.series_a.mean_fg_ari is not None:
                self.catalog.set_fg_ari(key, self.series_a.mean_fg_ari)
                self._refresh_table()
            self.episode_pick.value = key
            if self.b is not None:
                self._place_b()
            self._rebuild_plots()
            self.slider.value = 0
            self.slider.max = max(self.a.num_steps - 1, 1)
            self._frame_camera()
            self._refresh_status()
            self.a.show(0)
            self._update_cursor(0)

    def _place_b(self) -> None:
        assert self.a is not None and self.b is not None
        span = float(self.a.meshes.bounds[1][1] - self.a.meshes.bounds[0][1])
        self.b.place((0.0, span + 0.4, 0.0))

    def compare(self, key: str | None) -> None:
        """Shows a second episode beside A, synchronised by step (None removes it)."""
        with self._lock:
            self.b_key = key
            self.compare_pick.value = key or _NONE
            if self.b is not None:
                self.b.remove()
                self.b, self.series_b = None, None
            if key is not None:
                self.b = self._open_view(self.catalog.get(key), "/b", (0.0, 0.0, 0.0))
                self.b.set_mode(self.a.mode if self.a is not None else "rgb")
                self.series_b = EpisodeSeries.from_episode(self.b.ep)
                self._place_b()
                self.b.show(self.current_step)
            self._rebuild_plots()
            self._frame_camera()
            self._refresh_status()

    def _modes(self) -> tuple[str, ...]:
        has_slots = self.a is not None and self.a.has_slots
        return tuple(m for m in IMAGE_MODES if m != "slots" or has_slots)

    def _refresh_status(self) -> None:
        assert self.a is not None
        self.mode.options = self._modes()
        ep = self.a.ep
        s = ep.summary
        outcome = (
            "never finished"
            if s is None
            else (f"{'success' if s.success else 'failure'}, reward {s.reward:g}")
        )
        perception = []
        if self.a.has_slots:
            perception.append("slots")
        if self.a.has_affordances:
            perception.append("affordances")
        perception += [f"latent {n}" for n in self.a.latent_names]
        lines = [
            f"**{self.a_key}** — {ep.info.task}, seed {ep.info.seed}, {ep.info.policy}: {outcome}",
            f"perception: {', '.join(perception) if perception else 'none recorded'}",
        ]
        if self.b is not None:
            lines.append(f"compared with **{self.b_key}** (placed beside, +y)")
        self.status.content = "  \n".join(lines)

    def _rebuild_plots(self) -> None:
        for plot in self._plots:
            plot.remove()
        for extra in self._plot_extras:
            extra.remove()
        self._plots, self._plot_extras = [], []
        a = self.series_a
        assert a is not None
        with self.plots_folder:
            self._plots.append(
                CursorPlot(
                    self.server.gui,
                    "reward",
                    a.steps,
                    reward_series(a, self.series_b, b_label=self.b_key or "B"),
                )
            )
            if a.fg_ari is not None:
                self._plots.append(
                    CursorPlot(self.server.gui, "FG-ARI per frame", a.steps, {"fg_ari": a.fg_ari})
                )
            if a.affordances:
                choices = slot_choices(a)
                pick = self.server.gui.add_dropdown("slot", choices, initial_value=choices[0])
                self._plot_extras.append(pick)
                aff_plot = CursorPlot(
                    self.server.gui,
                    f"affordances, {choices[0]}",
                    a.steps,
                    affordance_series(a.affordances[int(choices[0].split()[1])]),
                )
                self._plots.append(aff_plot)

                @pick.on_update
                def _(_: viser.GuiEvent) -> None:
                    k = int(pick.value.split()[1])
                    aff_plot.handle.title = f"affordances, {pick.value}"
                    aff_plot._values = list(affordance_series(a.affordances[k]).values())
                    aff_plot._step = -1
                    aff_plot.set_cursor(self.current_step)

            for name, means in sorted(a.latents.items()):
                self._plots.append(
                    CursorPlot(
                        self.server.gui, f"latent {name} means", a.steps, latent_series(means)
                    )
                )

    def _frame_camera(self) -> None:
        """Points the view at the robot and objects (of both episodes when comparing)."""
        assert self.a is not None
        lo, hi = self.a.meshes.focus
        center = (lo + hi) / 2
        extent = float(np.linalg.norm(hi - lo))
        if self.b is not None:
            shift = float(self.a.meshes.bounds[1][1] - self.a.meshes.bounds[0][1]) + 0.4
            center[1] += shift / 2
            extent += shift
        position = center + np.array([0.7, -0.55, 0.45]) * max(extent, 0.3)
        cam = self.server.initial_camera
        cam.look_at = tuple(center)
        cam.position = tuple(position)
        for client in self.server.get_clients().values():
            client.camera.look_at = tuple(center)
            client.camera.position = tuple(position)

    # ------------------------------------------------------------------ timeline

    def set_step(self, step: int) -> None:
        """Moves the timeline: poses the scene(s) and updates every panel and plot."""
        with self._lock:
            if self.a is None:
                return
            step = min(max(int(step), 0), self.a.num_steps - 1)
            if int(self.slider.value) != step:
                self.slider.value = step  # re-enters through the slider callback
                return
            self.a.show(step)
            if self.b is not None:
                self.b.show(step)
            self._update_cursor(step)

    def _update_cursor(self, step: int) -> None:
        assert self.series_a is not None
        self.time_text.value = f"{self.series_a.times_s[step]:.2f} s  (step {step})"
        for plot in self._plots:
            plot.set_cursor(step)

    def set_mode(self, mode: str) -> None:
        """Switches the camera panels between rgb, segmentation, depth and slots."""
        with self._lock:
            for view in (self.a, self.b):
                if view is not None:
                    view.set_mode(mode)

    def _play_loop(self) -> None:
        while not self._closed:
            hz = 10.0
            if self.a is not None:
                hz = self.a.ep.info.control_hz * float(self.speed.value.rstrip("x"))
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
        parsed = parse_episode_path(request_path)
        if parsed is None:
            return False
        run, index, step = parsed
        name = f"episode_{index:04d}"
        for entry in self.catalog.entries:
            if entry.loadable and entry.path.parent.resolve() == run.resolve() and entry.path.name.startswith(name + "."):
                if entry.key != self.a_key:
                    self.load(entry.key)
                self.set_step(step)
                return True
        return False

    def _on_connect(self, client: viser.ClientHandle) -> None:
        # viser keeps each client's websocket connection; its request path carries the link
        connections = getattr(getattr(self.server, "_websock_server", None), "_live_connections", {})
        connection = connections.get(client.client_id)
        request = getattr(connection, "request", None)
        if request is not None:
            self.open_link(request.path)

    # ------------------------------------------------------------------ lifecycle

    @property
    def url(self) -> str:
        """Where a browser finds the viewer."""
        host = "127.0.0.1" if self.host in ("0.0.0.0", "") else self.host
        return f"http://{host}:{self.port}/"

    def close(self) -> None:
        """Stops the server and closes every episode (safe to call twice)."""
        if self._closed:
            return
        self._closed = True
        for view in (self.b, self.a):
            if view is not None:
                view.ep.close()
        self.server.stop()

    def __enter__(self) -> ViewerApp:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
