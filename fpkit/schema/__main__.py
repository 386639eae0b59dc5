"""``python -m fpkit.schema --write``: compile ``ifcs.proto`` with protoc (``grpcio-tools``) and
write its serialized descriptor to ``_ifcs_descriptor.py``; without ``--write``, check it."""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

from google.protobuf import descriptor_pb2

from fpkit.schema import PROTO_PATH

OUT = PROTO_PATH.with_name("_ifcs_descriptor.py")


def compiled() -> bytes:
    """``ifcs.proto`` compiled by protoc: its ``FileDescriptorProto``, serialized."""
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "ifcs.desc"
        subprocess.run([sys.executable, "-m", "grpc_tools.protoc", f"-I{PROTO_PATH.parent}",
                        f"--descriptor_set_out={out}", PROTO_PATH.name], check=True,
                       cwd=PROTO_PATH.parent)
        fds = descriptor_pb2.FileDescriptorSet.FromString(out.read_bytes())
    (f,) = fds.file
    for m in f.message_type:       # as protoc's generated code embeds it: no json_name
        for fld in m.field:
            fld.ClearField("json_name")
    return f.SerializeToString(deterministic=True)


def render(serialized: bytes) -> str:
    lines = ["    " + repr(serialized[i:i + 64]) for i in range(0, len(serialized), 64)]
    return ('"""The serialized ``FileDescriptorProto`` of ``ifcs.proto`` (what protoc embeds in '
            'generated\ncode). Written from the ``.proto`` by ``python -m fpkit.schema --write``; '
            '``tests/io/test_schema.py``\ncompiles ``ifcs.proto`` with protoc and fails if this '
            'differs."""\n\nSERIALIZED = (\n' + "\n".join(lines) + "\n)\n")


def main(argv: list[str]) -> int:
    text = render(compiled())
    if "--write" in argv:
        OUT.write_text(text)
        print(f"wrote {OUT}")
        return 0
    same = OUT.read_text() == text
    print(f"{OUT.name} is {'current' if same else 'stale: run python -m fpkit.schema --write'}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
