"""The app's wire format: ``DataPack`` and friends, defined by ``ifcs.proto``.

The message classes are built at import from the ``.proto``'s serialized descriptor
(:mod:`fpkit.schema._ifcs_descriptor`) through protobuf's descriptor pool and message factory,
not from protoc-generated code: generated modules pin the protobuf runtime to the protoc that
wrote them, while this works with every protobuf from 4.21 on (CI tests the oldest).
``tests/io/test_schema.py`` compiles ``ifcs.proto`` with protoc and fails if the committed
descriptor has drifted from it.
"""

from __future__ import annotations

from pathlib import Path

from google.protobuf import descriptor_pb2, descriptor_pool

from fpkit.schema._ifcs_descriptor import SERIALIZED

PROTO_PATH = Path(__file__).with_name("ifcs.proto")
PACKAGE = "ca.mcmaster.ilos.protobuf"


def _message_class(pool, full_name: str):
    desc = pool.FindMessageTypeByName(full_name)
    try:
        from google.protobuf.message_factory import GetMessageClass  # protobuf >= 4.21
    except ImportError:  # pragma: no cover - older runtimes
        from google.protobuf.message_factory import MessageFactory
        return MessageFactory(pool).GetPrototype(desc)
    return GetMessageClass(desc)


def _pool_with(proto: descriptor_pb2.FileDescriptorProto):
    pool = descriptor_pool.DescriptorPool()
    pool.Add(proto)
    return pool


_FILE = descriptor_pb2.FileDescriptorProto.FromString(SERIALIZED)
_POOL = _pool_with(_FILE)
DataPack = _message_class(_POOL, f"{PACKAGE}.DataPack")
LatLon = _message_class(_POOL, f"{PACKAGE}.LatLon")
RssItem = _message_class(_POOL, f"{PACKAGE}.RssItem")
SensorData1D = _message_class(_POOL, f"{PACKAGE}.SensorData1D")
SensorData3D = _message_class(_POOL, f"{PACKAGE}.SensorData3D")


def _header_class():
    """``DataPackHeader``: DataPack's singular fields only, derived from its descriptor.

    Parsing an upload as this type reads the identity, labels and device fields and keeps the
    repeated fields (readings, sensors, steps) as unparsed unknown-field bytes: the columnar
    decoder (:mod:`fpkit.io.wire`) reads those. Built from ``DataPack``'s own descriptor, so the
    two can never disagree on a field number or type.
    """
    proto = descriptor_pb2.FileDescriptorProto()
    proto.CopyFrom(_FILE)
    proto.name = "fpkit_ifcs_header.proto"
    proto.package = "fpkit.header"
    for m in proto.message_type:
        if m.name == "DataPack":
            m.name = "DataPackHeader"
            keep = [f for f in m.field if f.label != f.LABEL_REPEATED]
            del m.field[:]
            m.field.extend(keep)
        for f in m.field:
            if f.type_name:
                f.type_name = f.type_name.replace(f".{PACKAGE}.", ".fpkit.header.")
    return _message_class(_pool_with(proto), "fpkit.header.DataPackHeader")


DataPackHeader = _header_class()

__all__ = ["DataPack", "DataPackHeader", "LatLon", "RssItem", "SensorData1D", "SensorData3D",
           "PROTO_PATH"]
