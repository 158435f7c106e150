"""Regenerates `rolldeck_pb2.py` and `rolldeck.binpb` from `rolldeck.proto` (a dev-time step;
the output is committed).

`rolldeck.binpb` is a `FileDescriptorSet` with source info: the writer embeds it as the
schema of every rolldeck message, so the field comments of `rolldeck.proto` (units,
encodings, meanings) travel inside each episode file.

Run with any Python that has `grpcio-tools` whose bundled protoc is no newer than the
protobuf runtime rolldeck installs (gencode may be older than the runtime, never newer):

    python -m venv /tmp/gen && /tmp/gen/bin/pip install grpcio-tools
    /tmp/gen/bin/python recorder/proto/generate.py
"""

from __future__ import annotations

import sys
from pathlib import Path

_HERE = Path(__file__).resolve().parent


def main() -> int:
    """Runs protoc on every `.proto` file next to this script.

    Returns:
        protoc's exit code.
    """
    from grpc_tools import protoc  # dev-only dependency

    protos = sorted(p.name for p in _HERE.glob("*.proto"))
    args = ["protoc", f"-I{_HERE}", f"--python_out={_HERE}", f"--pyi_out={_HERE}",
            f"--descriptor_set_out={_HERE / 'rolldeck.binpb'}", "--include_source_info",
            "--include_imports", *protos]  # fmt: skip
    return int(protoc.main(args))


if __name__ == "__main__":
    sys.exit(main())
