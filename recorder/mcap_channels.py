"""`ChannelTable`: an MCAP writer's schemas and channels, registered from the topic registry.

Every topic's protobuf class comes from `recorder.topics`; each schema is embedded once as
a `FileDescriptorSet` (rolldeck's own with the field comments of `rolldeck.proto`).
"""

from __future__ import annotations

import functools
from pathlib import Path

from google.protobuf import descriptor_pb2
from google.protobuf.descriptor_pb2 import FileDescriptorSet
from google.protobuf.message import DecodeError, Message
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import Writer
from mcap_protobuf.schema import register_schema

from recorder import topics
from recorder.errors import RecorderError, UnknownTopicError
from recorder.proto import rolldeck_pb2 as pb


class ChannelTable:
    """Topic -> channel id of one MCAP writer; registers schema and channel on first use.

    Args:
        writer: A started MCAP writer.
    """

    def __init__(self, writer: Writer) -> None:
        self._writer = writer
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}

    def register(self, topic_names: list[str]) -> None:
        """Registers the channels of `topic_names` now, in order (ids follow that order).

        Raises:
            UnknownTopicError: A topic is not part of the episode format.
        """
        for topic in topic_names:
            self.channel(topic)

    def channel(self, topic: str) -> int:
        """Returns the channel id of `topic`, registering it (and its schema) if new.

        Raises:
            UnknownTopicError: The topic is not part of the episode format.
        """
        channel = self._channels.get(topic)
        if channel is None:
            kind = topics.kind_of(topic)
            if kind is None:
                raise UnknownTopicError(f"{topic}: not a rolldeck topic, no schema for it")
            channel = self._register(topic, kind.message_class)
        return channel

    def _register(self, topic: str, message_class: type[Message]) -> int:
        name = message_class.DESCRIPTOR.full_name
        if name not in self._schemas:
            if message_class.DESCRIPTOR.file.name == pb.DESCRIPTOR.name:
                # rolldeck's own messages: the descriptor set with the .proto's comments
                self._schemas[name] = self._writer.register_schema(
                    name=name, encoding=SchemaEncoding.Protobuf, data=rolldeck_descriptor_set()
                )
            else:
                self._schemas[name] = register_schema(self._writer, message_class)
        channel = self._writer.register_channel(
            topic=topic, message_encoding=MessageEncoding.Protobuf, schema_id=self._schemas[name]
        )
        self._channels[topic] = channel
        return channel


@functools.lru_cache(maxsize=1)
def rolldeck_descriptor_set() -> bytes:
    """`rolldeck.binpb`: rolldeck.proto's FileDescriptorSet with source info (field comments).

    Raises:
        RecorderError: The file is missing or does not describe the compiled messages.
    """
    path = Path(pb.__file__).with_name("rolldeck.binpb")
    try:
        data = path.read_bytes()
        fds = FileDescriptorSet.FromString(data)
    except (OSError, DecodeError) as err:
        raise RecorderError(f"{path}: unreadable schema descriptor set ({err})") from err
    files = {f.name: f for f in fds.file}
    compiled = descriptor_pb2.FileDescriptorProto()
    pb.DESCRIPTOR.CopyToProto(compiled)
    ours = files.get(pb.DESCRIPTOR.name)
    if ours is None or [m.name for m in ours.message_type] != [m.name for m in compiled.message_type]:
        raise RecorderError(f"{path}: out of date with rolldeck_pb2; run recorder/proto/generate.py")
    return data
