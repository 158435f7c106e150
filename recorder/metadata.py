"""Metadata converters: EpisodeInfo, EpisodeSummary and SceneBundle to MCAP metadata maps
(and attachments) and back, plus the schema version check every reader runs.

Part of the one conversion layer (`recorder.convert` re-exports every name here).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from typing import Any

from recorder import schema
from recorder.errors import CorruptEpisodeError, NotAnEpisodeError, SchemaVersionError
from recorder.records import CameraInfo, EpisodeInfo, EpisodeSummary, ObjectInfo, SceneBundle


def info_to_metadata(info: EpisodeInfo) -> dict[str, str]:
    """Encodes EpisodeInfo as the `rolldeck.episode` metadata map (strings; tables as JSON)."""
    return {
        "schema_version": str(schema.SCHEMA_VERSION),
        "task": info.task,
        "seed": str(info.seed),
        "policy": info.policy,
        "episode_index": str(info.episode_index),
        "control_hz": repr(float(info.control_hz)),
        "encoder": info.encoder or "",
        "config": json.dumps(info.config, sort_keys=True),
        "objects": json.dumps([dataclasses.asdict(o) for o in info.objects]),
        "cameras": json.dumps([dataclasses.asdict(c) for c in info.cameras]),
        "joint_names": json.dumps(list(info.joint_names)),
    }


def check_schema_version(meta: Mapping[str, str], where: str) -> int:
    """Returns the schema version of `rolldeck.episode` metadata, refusing unknown ones.

    Raises:
        SchemaVersionError: The version is missing, malformed or not known.
    """
    raw = meta.get("schema_version", "")
    if not (raw.isascii() and raw.isdigit() and len(raw) <= 9):
        raise SchemaVersionError(f"{where}: schema_version {raw!r} is not a version number")
    version = int(raw)
    if version not in schema.KNOWN_SCHEMA_VERSIONS:
        newest = max(schema.KNOWN_SCHEMA_VERSIONS)
        hint = "; upgrade rolldeck to read it" if version > newest else ""
        raise SchemaVersionError(
            f"{where}: written with rolldeck schema version {version}, this rolldeck reads "
            f"versions up to {newest}{hint}"
        )
    return version


def info_from_metadata(meta: Mapping[str, str], where: str = "episode") -> EpisodeInfo:
    """Decodes `rolldeck.episode` metadata.

    Raises:
        SchemaVersionError: Unknown schema version.
        NotAnEpisodeError: A field is missing or malformed.
    """
    check_schema_version(meta, where)
    try:
        control_hz = float(meta["control_hz"])
        if not (math.isfinite(control_hz) and control_hz > 0):
            raise ValueError(f"control_hz {meta['control_hz'][:20]!r} is not a positive rate")
        return EpisodeInfo(
            task=meta["task"],
            seed=int(meta["seed"]),
            policy=meta["policy"],
            episode_index=int(meta["episode_index"]),
            control_hz=control_hz,
            config=json.loads(meta["config"]),
            objects=tuple(_object(o) for o in json.loads(meta["objects"])),
            cameras=tuple(_camera(c) for c in json.loads(meta["cameras"])),
            joint_names=tuple(json.loads(meta["joint_names"])),
            encoder=meta.get("encoder") or None,
        )
    except (KeyError, TypeError, ValueError, RecursionError) as err:
        raise NotAnEpisodeError(
            f"{where}: malformed {schema.EPISODE_METADATA} metadata ({err!r})"
        ) from err


def _object(d: dict[str, Any]) -> ObjectInfo:
    return ObjectInfo(**{**d, "affordances": tuple(d["affordances"]), "rgba": tuple(d["rgba"])})


def _camera(d: dict[str, Any]) -> CameraInfo:
    return CameraInfo(**{**d, "position": tuple(d["position"]), "wxyz": tuple(d["wxyz"])})


def summary_to_metadata(summary: EpisodeSummary) -> dict[str, str]:
    """Encodes EpisodeSummary as the `rolldeck.episode_summary` metadata map."""
    return {
        "success": "true" if summary.success else "false",
        "reward": repr(float(summary.reward)),
        "length": str(summary.length),
        "terminated": "true" if summary.terminated else "false",
        "extra": json.dumps(summary.extra, sort_keys=True),
    }


def summary_from_metadata(meta: Mapping[str, str], where: str = "episode") -> EpisodeSummary:
    """Decodes `rolldeck.episode_summary` metadata.

    Raises:
        CorruptEpisodeError: A field is missing or malformed.
    """
    try:
        return EpisodeSummary(
            success=meta["success"] == "true",
            reward=float(meta["reward"]),
            length=int(meta["length"]),
            terminated=meta["terminated"] == "true",
            extra={k: float(v) for k, v in json.loads(meta["extra"]).items()},
        )
    except (KeyError, TypeError, ValueError, AttributeError, RecursionError) as err:
        raise CorruptEpisodeError(
            f"{where}: malformed {schema.SUMMARY_METADATA} metadata ({err!r})"
        ) from err


def scene_to_mcap(scene: SceneBundle) -> tuple[dict[str, str], list[tuple[str, str, bytes]]]:
    """Encodes a SceneBundle as `rolldeck.scene` metadata plus attachments.

    Returns:
        The metadata map and a list of (attachment name, media type, bytes).
    """
    attachments = [(schema.SCENE_ATTACHMENT, "application/xml", scene.mjcf_xml.encode())]
    for name in sorted(scene.assets):
        if "/" in name or "\\" in name:
            raise ValueError(f"scene asset names must be bare file names, got {name!r}")
        attachments.append((schema.ASSET_PREFIX + name, _media_type(name), scene.assets[name]))
    meta = {
        "body_names": json.dumps(list(scene.body_names)),
        "assets": json.dumps(sorted(scene.assets)),
    }
    return meta, attachments


def scene_from_mcap(
    meta: Mapping[str, str], attachments: Mapping[str, bytes], where: str = "episode"
) -> SceneBundle:
    """Decodes `rolldeck.scene` metadata and the scene attachments (name -> bytes).

    Raises:
        CorruptEpisodeError: The metadata or an attachment is missing.
    """
    try:
        names = json.loads(meta["assets"])
        return SceneBundle(
            mjcf_xml=attachments[schema.SCENE_ATTACHMENT].decode(),
            assets={n: attachments[schema.ASSET_PREFIX + n] for n in names},
            body_names=tuple(json.loads(meta["body_names"])),
        )
    except (KeyError, TypeError, ValueError, RecursionError) as err:
        raise CorruptEpisodeError(
            f"{where}: scene incomplete ({err!r} missing or malformed)"
        ) from err


def body_names_from_metadata(meta: Mapping[str, str], where: str = "episode") -> tuple[str, ...]:
    """Returns the recorded body names from `rolldeck.scene` metadata alone.

    Raises:
        CorruptEpisodeError: The metadata is missing or malformed.
    """
    try:
        return tuple(json.loads(meta["body_names"]))
    except (KeyError, TypeError, ValueError, RecursionError) as err:
        raise CorruptEpisodeError(
            f"{where}: {schema.SCENE_METADATA} metadata lacks body_names"
        ) from err


def _media_type(name: str) -> str:
    ext = name.rsplit(".", 1)[-1].lower()
    return {
        "stl": "model/stl",
        "obj": "model/obj",
        "png": "image/png",
        "xml": "application/xml",
        "msh": "application/octet-stream",
    }.get(ext, "application/octet-stream")
