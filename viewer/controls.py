"""The viewer's GUI controls (timeline, episode browser, image mode) and their wiring.

`ViewerControls` builds every handle once; `connect` routes their events to the app's
actions (`ViewerActions`), so the controls know nothing of panes, plots or episodes.
"""

from __future__ import annotations

from typing import Protocol

import viser

from viewer.catalog import SORT_KEYS
from viewer.compared import LAYOUTS, STEP_ALIGN
from viewer.episode_view import GHOST_NAMES, IMAGE_MODES

SPEEDS: tuple[str, ...] = ("0.25x", "0.5x", "1x", "2x", "4x", "8x")
"""Playback speeds, multiples of the episode's control rate."""
IMAGES_WIDTH = 560
"""Initial width of the docked camera-images window, CSS pixels (the user resizes it)."""
NONE = "(none)"
"""The compare dropdown's "no second episode" option."""


class ViewerActions(Protocol):
    """What the controls ask the app to do."""

    def set_step(self, step: int) -> None: ...
    def step_by(self, delta: int) -> None: ...
    def set_playing(self, playing: bool) -> None: ...
    def refresh_table(self, client: viser.ClientHandle | None = None) -> None: ...
    def pick(self, key: str) -> None: ...
    def pick_compare(self, key: str | None, slot: int = 0) -> None: ...
    def set_layout(self, layout: str) -> None: ...
    def set_align(self, align: str) -> None: ...
    def set_mode(self, mode: str) -> None: ...


class ViewerControls:
    """Every GUI handle of the viewer, in its folders.

    Args:
        gui: The server's GUI API.
    """

    def __init__(self, gui: viser.GuiApi) -> None:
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
            self.compare_picks = [
                gui.add_dropdown(f"compare {k + 1} ({name})", (NONE,))
                for k, name in enumerate(GHOST_NAMES.values())
            ]
            self.compare_pick = self.compare_picks[0]
            self.layout = gui.add_dropdown("compared", LAYOUTS, initial_value=LAYOUTS[0])
            self.align = gui.add_dropdown("align on", (STEP_ALIGN,), initial_value=STEP_ALIGN)
            self.table = gui.add_markdown("")
        with gui.add_folder("Images"):
            self.mode = gui.add_button_group("image", IMAGE_MODES)
            self.status = gui.add_markdown("")
        self.plots_folder = gui.add_folder("Plots")
        # the camera images get a window of their own, docked left and as wide as the
        # researcher drags it (images are what perception debugging looks at)
        self.images_panel = gui.add_panel()
        with self.images_panel.add_tab("Cameras"):
            self.cameras_folder = gui.add_folder("Cameras")
        self.images_panel.dock_left()
        self.images_panel.set_width(IMAGES_WIDTH)

    @property
    def speed_factor(self) -> float:
        """The chosen playback speed as a multiple of the control rate."""
        return float(self.speed.value.rstrip("x"))

    def connect(self, actions: ViewerActions) -> None:
        """Routes every control's events to the app."""

        @self.slider.on_update
        def _(_: viser.GuiEvent) -> None:
            actions.set_step(int(self.slider.value))

        @self.play_buttons.on_click
        def _(_: viser.GuiEvent) -> None:
            value = self.play_buttons.value
            if value in ("play", "pause"):
                actions.set_playing(value == "play")
            else:
                actions.set_playing(False)
                actions.step_by(1 if value.startswith("step") else -1)

        # the filter's typist alone is told why a filter is refused (the table is shared)
        self.filter_text.on_update(lambda event: actions.refresh_table(event.client))
        for handle in (self.sort, self.descending):
            handle.on_update(lambda _: actions.refresh_table())

        @self.episode_pick.on_update
        def _(_: viser.GuiEvent) -> None:
            actions.pick(self.episode_pick.value)

        for slot, pick in enumerate(self.compare_picks):

            def changed(_: viser.GuiEvent, slot: int = slot, pick: viser.GuiDropdownHandle[str] = pick) -> None:
                actions.pick_compare(None if pick.value == NONE else pick.value, slot)

            pick.on_update(changed)
        self.layout.on_update(lambda _: actions.set_layout(self.layout.value))
        self.align.on_update(lambda _: actions.set_align(self.align.value))

        @self.mode.on_click
        def _(_: viser.GuiEvent) -> None:
            actions.set_mode(self.mode.value)
