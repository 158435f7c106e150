"""What a Rerun recording of an episode logs once: layout, class names, meshes, cameras.

`RerunSink` sends these when it opens; the per-step columns are its own. Entity paths
match the sink's (`world/bodies/<body>`, `world/static`, `world/cameras/<cam>`), and
`rerun` is imported only when a function runs (rerun-sdk stays optional for the recorder).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np

from recorder.records import (
    AFFORDANCES,
    BACKGROUND_ID,
    ROBOT_ID,
    SLOT_COLOURS,
    TABLE_ID,
    EpisodeInfo,
)

SLOT_CLASS_BASE = 1000
"""Class id of slot k in the `slots` segmentation images is SLOT_CLASS_BASE + k."""


class MeshLike(Protocol):
    """A mesh attached to a recorded body (e.g. `recorder.scene_meshes.MeshPart`)."""

    @property
    def body(self) -> str | None: ...  # None: static, vertices in the world frame
    @property
    def vertices(self) -> np.ndarray: ...  # (V, 3) in the body frame
    @property
    def faces(self) -> np.ndarray: ...  # (F, 3) vertex indices
    @property
    def rgba(self) -> tuple[float, float, float, float]: ...


def xyzw(wxyz: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions from rolldeck's wxyz order to Rerun's xyzw, float32."""
    return np.asarray(wxyz, np.float32)[..., [1, 2, 3, 0]]


def blueprint(info: EpisodeInfo) -> object:
    """The default layout of an episode (`blueprint_for` its cameras)."""
    return blueprint_for([c.name for c in info.cameras])


def blueprint_for(cams: Sequence[str]) -> object:
    """The default layout: 3D scene left; camera images, reward and perception right."""
    import rerun.blueprint as rrb

    images = [
        rrb.Spatial2DView(
            origin=f"world/cameras/{c}",
            name=c,
            contents=[f"world/cameras/{c}/rgb", f"world/cameras/{c}/slots"],
        )
        for c in cams
    ]
    segs = [  # the pinhole's space as origin (an image as origin draws nothing)
        rrb.Spatial2DView(
            origin=f"world/cameras/{c}",
            name=f"{c} segmentation",
            contents=[f"world/cameras/{c}/segmentation"],
        )
        for c in cams
    ]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="world", name="scene"),
            rrb.Vertical(
                rrb.Horizontal(*images),
                rrb.Horizontal(*segs),
                rrb.Tabs(
                    rrb.TimeSeriesView(origin="reward", name="reward"),
                    rrb.TimeSeriesView(origin="reward_terms", name="reward terms"),
                    rrb.TimeSeriesView(origin="affordance_probs", name="affordances"),
                    rrb.BarChartView(origin="affordances", name="affordance bars"),
                    rrb.TimeSeriesView(origin="latents", name="latents"),
                ),
                row_shares=[2, 2, 2],
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def log_static(rec: Any, info: EpisodeInfo, meshes: Sequence[MeshLike]) -> None:
    """Logs the static facts of an episode to a `rerun.RecordingStream`.

    Args:
        rec: The recording stream.
        info: The episode's facts (objects name the segmentation classes; cameras).
        meshes: Meshes drawn below their bodies (`world/static` when `body` is None).
    """
    import rerun as rr

    rr.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True, recording=rec)
    classes = [
        (BACKGROUND_ID, "background", (30, 30, 34)),
        (TABLE_ID, "table", (158, 133, 102)),
        (ROBOT_ID, "robot", (200, 200, 205)),
    ]
    for o in info.objects:
        rgb = tuple(int(c * 255) for c in o.rgba[:3])
        classes.append((o.instance_id, f"{o.name} ({o.kind})", rgb))
    for k in range(64):
        classes.append((SLOT_CLASS_BASE + k, f"slot {k}", SLOT_COLOURS[k % len(SLOT_COLOURS)]))
    rr.log("/", rr.AnnotationContext(classes), static=True, recording=rec)
    counts: dict[str, int] = {}
    for part in meshes:
        base = "world/static" if part.body is None else f"world/bodies/{part.body}"
        n = counts.get(base, 0)
        counts[base] = n + 1
        rr.log(
            f"{base}/mesh_{n}",
            rr.Mesh3D(
                vertex_positions=np.asarray(part.vertices, np.float32),
                triangle_indices=np.asarray(part.faces, np.uint32),
                vertex_normals=vertex_normals(part.vertices, part.faces),
                albedo_factor=list(part.rgba),
            ),
            static=True,
            recording=rec,
        )
    for cam in info.cameras:
        path = f"world/cameras/{cam.name}"
        rr.log(
            path,
            rr.Transform3D(translation=cam.position, quaternion=xyzw(np.array(cam.wxyz))),
            static=True,
            recording=rec,
        )
        K = [[cam.fx, 0, cam.cx], [0, cam.fy, cam.cy], [0, 0, 1]]
        rr.log(
            path,
            rr.Pinhole(
                image_from_camera=K,
                resolution=[cam.width, cam.height],
                camera_xyz=rr.ViewCoordinates.RDF,
                image_plane_distance=0.15,
            ),
            static=True,
            recording=rec,
        )
    names = [f"{a}" for a in AFFORDANCES]
    rr.log("affordance_probs", rr.SeriesLines(names=names), static=True, recording=rec)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(V, 3) unit vertex normals of a triangle mesh (area-weighted face normals), float32."""
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    normals = np.zeros_like(v)
    if len(f):
        fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
        for j in range(3):
            np.add.at(normals, f[:, j], fn)
    norm = np.linalg.norm(normals, axis=1, keepdims=True)
    return (normals / np.where(norm > 0, norm, 1.0)).astype(np.float32)
