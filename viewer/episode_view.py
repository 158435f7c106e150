"""One episode in the viewer: its 3D scene nodes and image panels, posed at any step.

The scene is rebuilt from the recording alone (`viewer.meshes`, `recorder.scene_meshes`);
`show(step)` is the whole per-step update (body poses, frustum images, panels), sent as one
atomic batch.
"""

from __future__ import annotations

import math
import threading
from typing import Literal

import numpy as np
import viser

from analysis.replay import Episode
from recorder.records import AffordancePrediction, CameraFrame, Latent, SlotSet
from recorder.scene_meshes import SceneMeshes
from viewer import overlay
from viewer.image_panel import ImagePanel
from viewer.markup import plain_text
from viewer.meshes import extract_meshes

ImageMode = Literal["rgb", "segmentation", "depth", "slots"]
IMAGE_MODES: tuple[str, ...] = ("rgb", "segmentation", "depth", "slots")
"""What the camera panels show."""
GHOST_COLOURS: tuple[tuple[int, int, int], ...] = ((235, 120, 20), (30, 130, 230), (160, 60, 210))
"""One colour per compared episode drawn over the first (orange, blue, purple)."""
GHOST_NAMES = dict(zip(GHOST_COLOURS, ("orange", "blue", "purple"), strict=True))
GHOST_OPACITY = 0.35
FOLLOW = "as the viewer"
SPATIAL = "spatial"
"""The slot-variant choice of the spatial slots (`/perception/slots` itself)."""
PREDICTED, GOAL = "_predicted", "_goal"
"""Name suffixes of a latent controller's predicted next latent and goal latent."""


def recon_label(name: str) -> str:
    """What a latent's image shows: the frame beside the reconstruction it stands for."""
    if name.endswith(PREDICTED):
        return "frame | prediction of it (made at the push before)"
    if name.endswith(GOAL):
        return "frame | goal's reconstruction"
    return "input | reconstruction"
"""A camera panel's mode option "show what the viewer-wide image mode says"."""


def _rgb255(rgba: tuple[float, float, float, float]) -> tuple[int, int, int]:
    return (int(rgba[0] * 255), int(rgba[1] * 255), int(rgba[2] * 255))


class EpisodeView:
    """The scene nodes and GUI panels of one open episode.

    Args:
        server: The viser server.
        ep: The open episode (the view closes it in `remove`).
        gui: Folder the camera panels go into.
        root: Scene-tree prefix of this episode's nodes, e.g. "/a".
        offset: (3,) world translation of the whole episode (to place a second one beside).
        meshes: The scene's meshes, if already extracted.
        ghost: Draw the episode as a ghost over another one: its robot and objects in this
            one colour, semi-transparent (`GHOST_OPACITY`), no table, floor or camera
            frustums (the first episode draws those). None: a whole scene.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        ep: Episode,
        gui: viser.GuiApi,
        *,
        root: str,
        offset: tuple[float, float, float] = (0.0, 0.0, 0.0),
        meshes: SceneMeshes | None = None,
        ghost: tuple[int, int, int] | None = None,
    ) -> None:
        self.server = server
        self.ghost = ghost
        self._lock = threading.RLock()  # a panel's own mode dropdown redraws from viser's thread
        self.ep = ep
        self.root = root
        self.meshes = meshes if meshes is not None else extract_meshes(ep.scene)
        self.num_steps = ep.num_steps
        self.has_slots = ep.has_slots
        self.has_affordances = ep.has_affordances
        self.slot_variants = ep.slot_variants() if self.has_slots else []
        self.affordance_variants = ep.affordance_variants()
        self.slot_variant: str | None = None  # None: the spatial slots; else a variant's (SOLV's)
        self.latent_names = ep.latent_names()
        self.step = -1
        self._texture_step = -1
        self._frames: dict[str, CameraFrame] = {}
        self._lut = overlay.segmentation_lut(ep.info.objects)
        self._body_index = {name: i for i, name in enumerate(ep.body_names)}
        self._sent_pose: np.ndarray | None = None  # (N, 7) poses last sent, to skip bodies at rest
        scene = server.scene
        self._root = scene.add_frame(root, show_axes=False, position=offset)
        self._nodes: list[viser.SceneNodeHandle] = [self._root]
        lo, hi = self.meshes.bounds
        if ghost is None:
            self._add_floor(lo, hi)
        self._bodies: dict[str, viser.FrameHandle] = {}
        for part in self.meshes.parts:
            if part.body is None and ghost is not None:
                continue  # one table is enough
            if part.body is None:
                parent = f"{root}/static"
            else:
                parent = f"{root}/bodies/{part.body}"
                if part.body not in self._bodies:
                    frame = scene.add_frame(parent, show_axes=False)
                    self._bodies[part.body] = frame
                    self._nodes.append(frame)
            opacity = GHOST_OPACITY if ghost is not None else (None if part.rgba[3] >= 1 else part.rgba[3])
            self._nodes.append(
                scene.add_mesh_simple(
                    f"{parent}/{part.name.rsplit('/', 1)[-1]}",
                    part.vertices,
                    part.faces,
                    color=ghost if ghost is not None else _rgb255(part.rgba),
                    opacity=opacity,
                )
            )
        self._frustums: dict[str, viser.CameraFrustumHandle] = {}
        for cam in ep.info.cameras if ghost is None else ():
            fov = 2 * math.atan2(cam.height / 2, cam.fy)
            self._frustums[cam.name] = scene.add_camera_frustum(
                f"{root}/cameras/{cam.name}",
                fov=fov,
                aspect=cam.width / cam.height,
                scale=0.12,
                thickness=0.004,
                color=(40, 40, 40),
                image=np.zeros((cam.height, cam.width, 3), np.uint8),
                wxyz=cam.wxyz,
                position=cam.position,
            )
            self._nodes.append(self._frustums[cam.name])
        self._add_panels(gui, ep)
        self.mode: str = "rgb"

    def _add_floor(self, lo: np.ndarray, hi: np.ndarray) -> None:
        self._nodes.append(
            self.server.scene.add_grid(
                f"{self.root}/floor",
                width=float(hi[0] - lo[0]) + 1.0,
                height=float(hi[1] - lo[1]) + 1.0,
                position=((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, self.meshes.floor_z),
                cell_size=0.1,
                section_size=0.5,
            )
        )

    def _add_panels(self, gui: viser.GuiApi, ep: Episode) -> None:
        server = self.server
        self._panels: dict[str, ImagePanel] = {}
        self._panel_picks: dict[str, viser.GuiDropdownHandle[str]] = {}
        self._panel_modes: dict[str, str] = {}  # per camera, overriding `mode`
        self._recon: dict[str, viser.GuiImageHandle] = {}
        self._framed: np.ndarray | None = None
        label = f"Cameras {plain_text(ep.path.parent.name)}/{plain_text(ep.path.name)}"
        if self.ghost is not None:
            label += f" (ghost {GHOST_NAMES.get(self.ghost, 'colour')})"
        with gui.add_folder(label, expand_by_default=True) as folder:
            self._folder = folder
            slot_camera = ep.slots(step=0, latest=True).camera if self.has_slots and ep.num_steps else None
            self._slot_table: viser.GuiMarkdownHandle | None = None
            self._variant_pick: viser.GuiDropdownHandle[str] | None = None
            for cam in ep.info.cameras:
                self._panels[cam.name] = ImagePanel(server.gui, cam.name, (cam.height, cam.width))
                modes = (FOLLOW, *(m for m in IMAGE_MODES if m != "slots" or cam.name == slot_camera))
                pick = server.gui.add_dropdown(f"{plain_text(cam.name)} shows", modes, initial_value=FOLLOW)
                pick.on_update(lambda _, cam=cam.name, pick=pick: self.set_panel_mode(cam, pick.value))
                self._panel_picks[cam.name] = pick
                if cam.name == slot_camera and self.slot_variants:
                    variant = server.gui.add_dropdown(f"{plain_text(cam.name)} slots of", (SPATIAL, *self.slot_variants),
                                                      initial_value=SPATIAL)
                    variant.on_update(lambda _, v=variant: self.set_slot_variant(v.value))
                    self._variant_pick = variant
                if cam.name == slot_camera and (self.has_affordances or self.affordance_variants):
                    self._slot_table = server.gui.add_markdown("", visible=False)
            for name in self.latent_names:
                self._recon[name] = server.gui.add_image(
                    np.zeros((8, 17, 3), np.uint8),
                    label=f"VAE {plain_text(name)}: {recon_label(name)}",
                    format="png",
                    visible=False,
                )

    # ------------------------------------------------------------------ per step

    def panel_mode(self, camera: str) -> str:
        """What a camera's panel shows: its own choice, else the viewer-wide mode."""
        return self._panel_modes.get(camera, self.mode)

    def _panel_image(self, frame: CameraFrame, step: int) -> np.ndarray:
        mode = self.panel_mode(frame.camera)
        if mode == "segmentation" and frame.segmentation is not None:
            return overlay.colorize_segmentation(frame.segmentation, self._lut)
        if mode == "depth" and frame.depth is not None:
            return overlay.colorize_depth(frame.depth)
        if mode == "slots" and self.has_slots:
            slots, aff = self.shown_slots(step)
            if slots is not None and slots.camera == frame.camera:
                return overlay.slot_overlay(frame.rgb, slots, aff)
        return frame.rgb

    def shown_slots(self, step: int) -> tuple[SlotSet | None, AffordancePrediction | None]:
        """The slot set drawn at a step and the affordances labelling it: the latest at or
        before the step (what a policy acting every few steps saw), of `slot_variant`: a
        variant recorded with shared (K, 0, 0) masks is drawn with the spatial set's masks,
        labelled with the head that scored the variant's own slots."""
        slots = self.ep.slots(step=step, latest=True)
        variant = self.slot_variant
        if slots is None or variant is None:
            return slots, self.ep.affordances(step=step, latest=True) if self.has_affordances else None
        own = self.ep.slots(step=step, latest=True, variant=variant)
        if own is not None and own.masks.shape[1] > 0:
            slots = own
        return slots, self.ep.affordances(step=step, latest=True, variant=variant)

    def set_slot_variant(self, variant: str | None) -> None:
        """Shows a slot variant's slots (None or SPATIAL: the spatial binder's) and redraws."""
        variant = None if variant in (None, SPATIAL) else variant
        if variant is not None and variant not in self.slot_variants:
            raise ValueError(f"no slot variant {variant!r} (recorded: {', '.join(self.slot_variants) or 'none'})")
        self.slot_variant = variant
        pick = self._variant_pick
        if pick is not None and pick.value != (variant or SPATIAL):
            pick.value = variant or SPATIAL
        self._redraw()

    def show(self, step: int) -> None:
        """Poses every body and updates every camera panel for a step (clamped to this
        episode); the frustum textures follow with `show_textures`."""
        with self._lock:
            self._show(step)

    def _show(self, step: int) -> None:
        step = min(max(int(step), 0), self.num_steps - 1)
        if step == self.step:
            return
        self.step = step
        poses = self.ep.poses(step)
        frames = {cam.name: self.ep.frame(cam.name, step=step) for cam in self.ep.info.cameras}
        self._frames = frames
        pose = np.concatenate([poses.position, poses.wxyz], axis=1)
        moved = np.ones(len(pose), bool) if self._sent_pose is None else np.any(pose != self._sent_pose, axis=1)
        self._sent_pose = pose
        with self.server.atomic():
            for name, handle in self._bodies.items():
                i = self._body_index[name]
                if moved[i]:  # bodies at rest cost nothing (viser's own check is per body)
                    handle.position = poses.position[i]
                    handle.wxyz = poses.wxyz[i]
            for name, frame in frames.items():
                self._show_panel(name, frame, step)
            if self._slot_table is not None:
                self._show_slot_table(step)
            for name, handle in self._recon.items():
                lat = self._latent_shown(name, step)
                if lat is None or lat.reconstruction is None:
                    handle.visible = False
                    continue
                seen = frames.get(lat.camera) or next(iter(frames.values()))  # the frame it encoded
                handle.image = overlay.upscale(overlay.side_by_side(seen.rgb, lat.reconstruction))
                handle.visible = True

    def _latent_shown(self, name: str, step: int) -> Latent | None:
        """The latent of `name` shown at a step: the latest at or before it; for a planner's
        `<vae>_predicted`, the prediction made at the frame before the shown one, i.e. the
        prediction *of* the frame now on screen."""
        if not name.endswith(PREDICTED):
            return self.ep.latent(name, step=step, latest=True)
        if self._framed is None:
            self._framed = self.ep.frame_steps()
        shown = int(np.searchsorted(self._framed, step, side="right")) - 1
        if shown < 1:
            return None
        return self.ep.latent(name, step=int(self._framed[shown - 1]), latest=True)

    def show_textures(self) -> None:
        """Gives the camera frustums the current step's images (the app rate-limits this
        while the timeline is dragged: `viewer.throttle`)."""
        with self._lock:
            if self.step < 0 or self._texture_step == self.step or not self._frustums:
                return
            self._texture_step = self.step
            with self.server.atomic():
                for name, handle in self._frustums.items():
                    handle.image = self._frames[name].rgb

    def _show_panel(self, camera: str, frame: CameraFrame, step: int) -> None:
        """A camera panel's image: the recorded bytes in RGB mode, else a PNG of the labels."""
        image = self._panel_image(frame, step)
        if image is frame.rgb:
            self._panels[camera].show_encoded(frame.rgb, *self.ep.encoded_rgb(camera, step=step))
        else:
            self._panels[camera].show_array(image)

    def _show_slot_table(self, step: int) -> None:
        """In slots mode, each slot's predicted affordances under the slot camera's image."""
        assert self._slot_table is not None
        slots, aff = self.shown_slots(step)
        if slots is None or self.panel_mode(slots.camera) != "slots":
            self._slot_table.visible = False
            return
        self._slot_table.content = overlay.slot_table(slots, aff) if slots is not None else ""
        self._slot_table.visible = slots is not None

    def set_mode(self, mode: str) -> None:
        """Switches what the camera panels show and redraws the current step.

        Photos go as recorded (`viewer.image_panel`); label images (segmentation, depth
        colours, slots) as PNG, whose hard edges and text JPEG would smear.
        """
        self.mode = mode
        self._redraw()

    def set_panel_mode(self, camera: str, mode: str) -> None:
        """One camera's panel shows `mode` (`FOLLOW`: the viewer-wide mode again)."""
        if mode == FOLLOW:
            self._panel_modes.pop(camera, None)
        else:
            self._panel_modes[camera] = mode
        if self._panel_picks[camera].value != mode:
            self._panel_picks[camera].value = mode
        self._redraw()

    def _redraw(self) -> None:
        with self._lock:
            step, self.step = self.step, -1
            self._show(max(step, 0))

    def place(self, offset: tuple[float, float, float]) -> None:
        """Moves the whole episode (scene and cameras) by a world translation."""
        self._root.position = offset

    def body_position(self, name: str) -> np.ndarray:
        """(3,) position last sent for a body (for tests)."""
        return np.asarray(self._bodies[name].position)

    def remove(self) -> None:
        """Removes every node and panel and closes the episode."""
        for node in reversed(self._nodes):
            node.remove()
        self._folder.remove()  # and the panels in it
        self.ep.close()
