"""An episode file explains itself: a reader with only mcap, protobuf, numpy, Pillow and
scikit-learn (nothing of rolldeck) interprets every channel and recomputes the report's
figures from the file.

It learns the message layouts and their field comments from the embedded schemas, the
label names, units, id meanings and encodings from `rolldeck.conventions`, and which model
produced each perception channel from `rolldeck.perception`.
"""

from __future__ import annotations

import io
import json
from collections import defaultdict
from pathlib import Path

import numpy as np
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader
from PIL import Image
from sklearn.metrics import adjusted_rand_score

RECORDINGS = Path(__file__).resolve().parents[2] / "recordings"
EPISODE = RECORDINGS / "pour_perception" / "episode_0000.mcap"
DTYPES = {"FLOAT32": "<f4", "FLOAT64": "<f8", "UINT8": "u1", "UINT16": "<u2", "INT32": "<i4",
          "INT64": "<i8"}  # fmt: skip


class _Outsider:
    """Everything a generic tool would do: schemas -> message classes, then decode."""

    def __init__(self, path: Path) -> None:
        self.pool = descriptor_pool.DescriptorPool()
        self.files: dict[str, descriptor_pb2.FileDescriptorProto] = {}
        self.messages: dict[str, list[tuple[int, object]]] = defaultdict(list)
        with open(path, "rb") as f:
            reader = make_reader(f)
            self.metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            for schema, channel, message in reader.iter_messages():
                cls = self._class(schema.name, schema.data)
                self.messages[channel.topic].append((message.log_time, cls.FromString(message.data)))

    def _class(self, name: str, data: bytes):
        fds = descriptor_pb2.FileDescriptorSet.FromString(data)
        for file in fds.file:
            if file.name not in self.files:
                self.files[file.name] = file
                self.pool.Add(file)
        return message_factory.GetMessageClass(self.pool.FindMessageTypeByName(name))

    def comment(self, message: str, field: str) -> str:
        """The .proto comment of `message.field`, from the embedded source info."""
        for file in self.files.values():
            for m_index, msg in enumerate(file.message_type):
                if f"{file.package}.{msg.name}" != message:
                    continue
                f_index = [f.name for f in msg.field].index(field)
                for loc in file.source_code_info.location:
                    if list(loc.path) == [4, m_index, 2, f_index]:
                        return loc.leading_comments
        raise KeyError(f"{message}.{field}")

    @staticmethod
    def tensor(msg) -> np.ndarray:
        dtype = msg.DESCRIPTOR.fields_by_name["dtype"].enum_type.values_by_number[msg.dtype].name
        return np.frombuffer(msg.data, DTYPES[dtype]).reshape(tuple(msg.shape))


def test_a_generic_reader_learns_labels_units_ids_encodings_and_sources() -> None:
    out = _Outsider(EPISODE)
    conv = out.metadata["rolldeck.conventions"]
    labels = json.loads(conv["affordance_labels"])
    assert labels == ["foldable", "rollable", "squeezable", "containment", "tearable"]
    ids = json.loads(conv["segmentation_ids"])
    assert ids["0"].startswith("background") and ids["1"] == "table" and "robot" in ids["2"]
    assert "instance_id" in ids["3+"] and conv["depth_no_hit"] == "0.0"
    units = json.loads(conv["units"])
    assert units["rolldeck.Step.joint_pos"] == "rad" and "nanoseconds" in units["time"]
    encodings = json.loads(conv["encodings"])
    assert "round(255 m)" in encodings["uint8 slot masks"]
    assert "0 means no surface was hit" in encodings["depth"]
    # the schema's own comments travel in the file
    assert "round(255 m)" in out.comment("rolldeck.SlotSet", "masks")
    assert "rad" in out.comment("rolldeck.Step", "joint_pos")
    assert "foldable, rollable" in out.comment("rolldeck.AffordancePrediction", "probabilities")
    # which model made each perception channel, from what input
    manifest = json.loads((EPISODE.parent / "run.json").read_text())
    sources = {t: json.loads(v) for t, v in out.metadata["rolldeck.perception"].items()}
    vae = sources["/perception/latent/conv_vae"]
    assert vae == [{"camera": "close", "model": "conv_vae", "input": "rgb", "input_width": 64,
                    "input_height": 64,
                    "checkpoint_sha256": manifest["checkpoints"]["conv_vae"]}]  # fmt: skip
    assert sources["/perception/slots"][0]["checkpoint_sha256"] == manifest["checkpoints"]["slots"]
    _, latent = out.messages["/perception/latent/conv_vae"][0]
    assert latent.camera == "close" and latent.source.checkpoint_sha256 == vae[0]["checkpoint_sha256"]
    prov = out.metadata["rolldeck.provenance"]
    assert {"python", "mujoco", "numpy", "torch", "protobuf", "mcap", "rolldeck"} <= set(prov)


def test_a_generic_reader_recomputes_the_report_figures() -> None:
    out = _Outsider(EPISODE)
    golden = json.loads((EPISODE.parent / "golden_metrics.json").read_text())
    figures = golden["episodes"][EPISODE.name]
    objects = json.loads(out.metadata["rolldeck.episode"]["objects"])
    # the report scores pour's 12 spheres as one object (analysis/metrics/grouping.py)
    spheres = sorted(o["instance_id"] for o in objects if o["kind"] == "sphere")
    seg = dict(out.messages["/camera/close/segmentation"])
    ari, obj_ari = [], []
    for t, slot_set in out.messages["/perception/slots"]:
        masks = out.tensor(slot_set.masks)  # (K, H, W) uint8 = round(255 m)
        pred = np.argmax(masks, axis=0).ravel()
        msg = seg[t]
        true = np.frombuffer(msg.data, "<u2").reshape(msg.height, msg.width).astype(np.int64)
        true = np.where(np.isin(true, spheres), spheres[0], true).ravel()
        ari.append(adjusted_rand_score(true, pred))
        objects_only = true >= 3
        if objects_only.any():
            obj_ari.append(adjusted_rand_score(true[objects_only], pred[objects_only]))
    assert abs(np.mean(ari) - figures["segmentation/ari"]) < 1e-9
    assert abs(np.mean(obj_ari) - figures["segmentation/object_fg_ari"]) < 1e-9
    # the conv VAE's BCE, against the frames it saw: the camera and input size it records
    rgb = dict(out.messages["/camera/close/rgb"])
    bces = []
    for t, latent in out.messages["/perception/latent/conv_vae"]:
        recon = out.tensor(latent.reconstruction).astype(np.float64) / 255.0
        frame = Image.open(io.BytesIO(rgb[t].data)).convert("RGB")
        size = (latent.source.input_width, latent.source.input_height)
        target = np.asarray(frame.resize(size, Image.Resampling.BILINEAR), np.float64) / 255.0
        p = np.clip(recon, 1e-7, 1 - 1e-7)
        bces.append(-np.sum(target * np.log(p) + (1 - target) * np.log(1 - p)))
    assert abs(np.mean(bces) - figures["latent/conv_vae/bce"]) < 1e-3 * figures["latent/conv_vae/bce"]
