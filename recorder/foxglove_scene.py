"""What Foxglove needs to show an episode from the file alone, in Foxglove's own schemas.

* `/scene`: one `foxglove.SceneUpdate` at time 0. Each recorded body is an entity whose
  `frame_id` is its `/tf` frame, `frame_locked` so it follows that frame, holding its meshes
  as `ModelPrimitive`s with the triangles embedded as binary glTF (static scenery, the
  table, is one entity in the `world` frame). Lifetime 0: it stays for the whole episode.
* `/camera/<cam>/annotations`: `foxglove.ImageAnnotations` beside each slot set that has
  affordance predictions: every slot that owns pixels gets its outline (the bounding box of
  the pixels it wins, in the slot's colour) and a label naming the affordances it is
  predicted to have (probability >= 0.5, each with its probability; "none" if no label
  reaches it), at the centroid of those pixels, in the camera image's pixel coordinates.

The recorder knows no MJCF compiler: meshes come from the caller (`recorder.scene_meshes`
of the compiled MJCF), as for the Rerun sink.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.PointsAnnotation_pb2 import PointsAnnotation
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf.timestamp_pb2 import Timestamp

from recorder import schema
from recorder.records import AFFORDANCES, SLOT_COLOURS, AffordancePrediction, SlotSet
from recorder.rerun_static import MeshLike

GLTF_MEDIA_TYPE = "model/gltf-binary"
LABEL_THRESHOLD = 0.5
"""An affordance is named in a slot's label when its probability reaches this."""


def glb(vertices: np.ndarray, faces: np.ndarray) -> bytes:
    """One triangle mesh as binary glTF (positions float32, indices, normals)."""
    import trimesh  # here, not at the top: readers of `recorder` don't pay for it (~0.6 s)

    mesh = trimesh.Trimesh(
        vertices=np.asarray(vertices, np.float64), faces=np.asarray(faces, np.int64), process=False
    )
    return bytes(mesh.export(file_type="glb"))


def _stamp(t_ns: int) -> Timestamp:
    s, ns = divmod(int(t_ns), 1_000_000_000)
    return Timestamp(seconds=s, nanos=ns)


def scene_update(parts: Sequence[MeshLike]) -> SceneUpdate:
    """The scene as Foxglove entities: one per recorded body (plus `world` for static parts).

    Args:
        parts: Meshes in their body's frame (world frame when `body` is None).
    """
    msg = SceneUpdate()
    entities = {}
    for part in parts:
        frame = schema.WORLD_FRAME if part.body is None else part.body
        entity = entities.get(frame)
        if entity is None:
            entity = msg.entities.add(
                timestamp=_stamp(0), frame_id=frame, id=f"body/{frame}", frame_locked=True
            )
            entity.metadata.add(key="body", value=frame)
            entities[frame] = entity
        model = entity.models.add(
            media_type=GLTF_MEDIA_TYPE,
            data=glb(part.vertices, part.faces),
            override_color=True,
        )
        model.pose.orientation.w = 1.0
        model.scale.x = model.scale.y = model.scale.z = 1.0
        r, g, b, a = (float(c) for c in part.rgba)
        model.color.CopyFrom(Color(r=r, g=g, b=b, a=a))
    return msg


@functools.lru_cache(maxsize=64)
def _slot_color(k: int, alpha: float) -> Color:
    r, g, b = SLOT_COLOURS[k % len(SLOT_COLOURS)]
    return Color(r=r / 255.0, g=g / 255.0, b=b / 255.0, a=alpha)


def affordance_annotations(
    slots: SlotSet, affordances: AffordancePrediction, t_ns: int
) -> ImageAnnotations:
    """Outlines every slot that wins pixels and labels it with its predicted affordances.

    Args:
        slots: The slot set the predictions score (masks at the camera's resolution).
        affordances: Its per-slot probabilities.
        t_ns: Simulation time of the image (the annotations' timestamp).
    """
    masks = np.asarray(slots.masks)
    owner = np.argmax(masks, axis=0)
    h = owner.shape[0]
    font = max(6.0, h / 10.0)
    out = ImageAnnotations()
    stamp = _stamp(t_ns)
    probs = np.asarray(affordances.probabilities, np.float64)
    for row, sid in enumerate(np.asarray(affordances.slot_ids).tolist()):
        ys, xs = np.nonzero(owner == sid)
        if len(xs) == 0:
            continue
        names = [
            f"{a} {p:.2f}"
            for a, p in zip(AFFORDANCES, probs[row], strict=True)
            if p >= LABEL_THRESHOLD
        ]
        x0, x1, y0, y1 = float(xs.min()), float(xs.max() + 1), float(ys.min()), float(ys.max() + 1)
        box = out.points.add(
            timestamp=stamp,
            type=PointsAnnotation.Type.LINE_LOOP,
            thickness=1.0,
            outline_color=_slot_color(sid, 1.0),
        )
        for x, y in ((x0, y0), (x1, y0), (x1, y1), (x0, y1)):
            box.points.add(x=x, y=y)
        text = out.texts.add(
            timestamp=stamp,
            text=f"slot {sid}: {', '.join(names) or 'none'}",
            font_size=font,
            text_color=Color(r=1.0, g=1.0, b=1.0, a=1.0),
            background_color=_slot_color(sid, 0.7),
        )
        text.position.x, text.position.y = float(xs.mean() + 0.5), float(ys.mean() + 0.5)
    return out
