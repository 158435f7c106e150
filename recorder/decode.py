"""`decode(topic, data)`: one recorded message's bytes to its typed record.

Readers never parse bytes themselves: the topic's kind (`recorder.topics`) gives the
protobuf class and the converter.
"""

from __future__ import annotations

from typing import Any

from google.protobuf.message import DecodeError

from recorder.errors import CorruptEpisodeError, UnknownTopicError
from recorder.topics import kind_of


def decode(topic: str, data: bytes) -> Any:
    """Parses one message of `topic` and returns its record.

    Args:
        topic: The message's topic (e.g. "/camera/front/rgb").
        data: The serialized message.

    Returns:
        The record of the topic's kind (`TopicKind.record_type`): a `Step`, `BodyPoses` of
        every frame, an image array, a `Calibration`, a `SlotSet`, ...

    Raises:
        UnknownTopicError: The topic is not part of the episode format.
        CorruptEpisodeError: The bytes do not decode to a message of that kind.
    """
    msg = parse(topic, data)
    kind = kind_of(topic)
    assert kind is not None  # parse checked it
    try:
        return kind.from_proto(msg)
    except CorruptEpisodeError as err:
        raise CorruptEpisodeError(f"{topic}: {err}") from err
    except (ValueError, OSError) as err:  # bad array shape, unreadable image bytes
        raise CorruptEpisodeError(
            f"{topic}: undecodable {kind.schema_name} message ({err})"
        ) from err


def parse(topic: str, data: bytes) -> Any:
    """Parses one message of `topic` into its protobuf message, without converting it to a
    record (e.g. a `CompressedImage` whose bytes are passed on as they are).

    Raises:
        UnknownTopicError: The topic is not part of the episode format.
        CorruptEpisodeError: The bytes do not parse as a message of that kind.
    """
    kind = kind_of(topic)
    if kind is None:
        raise UnknownTopicError(f"{topic}: not a rolldeck topic, no decoder for it")
    msg = kind.message_class()
    try:
        msg.ParseFromString(data)
    except DecodeError as err:
        raise CorruptEpisodeError(f"{topic}: undecodable {kind.schema_name} message") from err
    return msg
