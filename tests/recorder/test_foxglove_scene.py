"""Foxglove's view from the file alone: `/scene` and `/camera/<cam>/annotations`, read with
only `mcap` and the foxglove protobuf schemas, as Foxglove (or Lichtblick) reads them."""

from __future__ import annotations

import io
from pathlib import Path

import mujoco
import numpy as np
import pytest
import trimesh
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from mcap.reader import make_reader

from recorder import schema
from recorder.foxglove_scene import GLTF_MEDIA_TYPE, affordance_annotations, scene_update
from recorder.records import AFFORDANCES, AffordancePrediction, SlotSet
from recorder.scene_meshes import scene_meshes

ROOT = Path(__file__).resolve().parents[2]
PERCEPTION = ROOT / "recordings" / "pour_perception" / "episode_0000.mcap"
PUSH3 = ROOT / "recordings" / "push_3obj" / "episode_0000.mcap"


def _messages(path: Path, topic: str) -> list[tuple[int, bytes]]:
    with path.open("rb") as f:
        reader = make_reader(f)
        return [(m.log_time, m.data) for _, _, m in reader.iter_messages(topics=[topic])]


@pytest.mark.parametrize("path", [PERCEPTION, PUSH3], ids=["pour", "push_3obj"])
def test_every_recorded_body_is_an_entity_locked_to_its_tf_frame(path: Path) -> None:
    (t, data), = _messages(path, schema.SCENE_TOPIC)
    assert t == 0
    update = SceneUpdate.FromString(data)
    tf = FrameTransforms.FromString(_messages(path, schema.TF_TOPIC)[0][1])
    frames = {x.child_frame_id for x in tf.transforms} | {schema.WORLD_FRAME}
    ids = [e.id for e in update.entities]
    assert len(ids) == len(set(ids))
    for entity in update.entities:
        assert entity.frame_id in frames, entity.frame_id
        assert entity.frame_locked and entity.lifetime.seconds == 0 and entity.lifetime.nanos == 0
        assert entity.models, entity.id
        for model in entity.models:
            assert model.media_type == GLTF_MEDIA_TYPE and model.override_color
            mesh = trimesh.load(io.BytesIO(model.data), file_type="glb", force="mesh")
            assert len(mesh.faces) > 0
    bodies = {e.frame_id for e in update.entities}
    assert {"panda0_link0", "panda0_link7", "panda0_leftfinger"} <= bodies
    assert schema.WORLD_FRAME in bodies  # the table


def test_scene_update_keeps_every_triangle_and_colour() -> None:
    from analysis.replay import open_episode

    with open_episode(PUSH3) as ep:
        scene = ep.scene
    model = mujoco.MjModel.from_xml_string(scene.mjcf_xml, dict(scene.assets))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    parts = scene_meshes(model, data, scene.body_names).parts
    update = scene_update(parts)
    models = [(e.frame_id, m) for e in update.entities for m in e.models]
    assert len(models) == len(parts)
    by_frame: dict[str, list[tuple[int, tuple[float, ...]]]] = {}
    for frame, m in models:
        mesh = trimesh.load(io.BytesIO(m.data), file_type="glb", force="mesh")
        by_frame.setdefault(frame, []).append(
            (len(mesh.faces), (m.color.r, m.color.g, m.color.b, m.color.a))
        )
    for part in parts:
        frame = part.body or schema.WORLD_FRAME
        expected = (len(part.faces), tuple(float(np.float32(c)) for c in part.rgba))
        got = [(n, tuple(float(np.float32(c)) for c in rgba)) for n, rgba in by_frame[frame]]
        assert expected in got, (part.name, expected, got)


def test_annotations_label_each_slot_at_its_pixels() -> None:
    masks = np.zeros((3, 20, 30), np.float32)
    masks[0] = 1.0
    masks[0, 2:6, 4:10], masks[1, 2:6, 4:10] = 0.0, 1.0  # slot 1 owns a 4x6 box
    probs = np.array([[0.1, 0.9, 0.2, 0.7, 0.0], [0.0, 0.1, 0.0, 0.95, 0.0], [0.9] * 5], np.float32)
    slots = SlotSet("close", np.zeros((3, 4), np.float32), masks)
    pred = AffordancePrediction("close", np.arange(3, dtype=np.int32), probs)
    out = affordance_annotations(slots, pred, 1_500_000_000)
    texts = {t.text: t for t in out.texts}
    assert set(texts) == {"slot 0: rollable 0.90, containment 0.70", "slot 1: containment 0.95"}
    label = texts["slot 1: containment 0.95"]
    assert (label.position.x, label.position.y) == (7.0, 4.0)  # centre of pixels 4..9, 2..5
    assert label.timestamp.seconds == 1 and label.timestamp.nanos == 500_000_000
    box = [(p.x, p.y) for p in out.points[1].points]
    assert box == [(4.0, 2.0), (10.0, 2.0), (10.0, 6.0), (4.0, 6.0)]
    assert len(out.points) == 2  # slot 2 owns no pixel: nothing drawn for it


def test_recorded_annotations_follow_the_recorded_predictions() -> None:
    from recorder.convert import affordances_from_proto, slots_from_proto
    from recorder.proto import rolldeck_pb2 as pb

    annotations = _messages(PERCEPTION, schema.camera_topic("close", schema.ANNOTATIONS))
    predictions = _messages(PERCEPTION, schema.AFFORDANCES_TOPIC)
    slot_sets = _messages(PERCEPTION, schema.SLOTS_TOPIC)
    assert len(annotations) == len(predictions) == len(slot_sets) > 0
    width = 64
    for (ta, a), (tp, p), (ts, s) in zip(annotations, predictions, slot_sets, strict=True):
        assert ta == tp == ts
        msg = ImageAnnotations.FromString(a)
        pred = affordances_from_proto(pb.AffordancePrediction.FromString(p))
        slots = slots_from_proto(pb.SlotSet.FromString(s))
        owners = set(np.unique(np.argmax(slots.masks, axis=0)).tolist())
        assert len(msg.texts) == len(owners & set(pred.slot_ids.tolist()))
        for text in msg.texts:
            sid = int(text.text.split(":")[0].removeprefix("slot "))
            named = [a for a, q in zip(AFFORDANCES, pred.probabilities[sid], strict=True) if q >= 0.5]
            assert text.text.split(": ")[1].startswith(named[0] if named else "none")
            assert 0 <= text.position.x <= width and 0 <= text.position.y <= width
