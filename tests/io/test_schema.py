"""The wire format: the .proto matches the app's DataPack, and the committed module matches it."""


import pytest

from fpkit.schema import DataPack

# the field table of ../shared/data/README.md: message -> {name: (number, label, type)}
EXPECTED = {
    "LatLon": {"latitude": (1, "required", "double"), "longitude": (2, "required", "double")},
    "RssItem": {"scanNum": (1, "required", "int32"), "timestamp": (2, "required", "int64"),
                "bssid": (3, "required", "string"), "ssid": (4, "optional", "string"),
                "level": (5, "required", "int32"), "frequency": (6, "optional", "int32"),
                "location": (7, "optional", "LatLon")},
    "SensorData1D": {"value": (1, "required", "float"), "timestamp": (2, "required", "int64")},
    "SensorData3D": {"x": (1, "required", "float"), "y": (2, "required", "float"),
                     "z": (3, "required", "float"), "timestamp": (4, "required", "int64")},
    "DataPack": {
        "macID": (1, "required", "string"), "collectMode": (2, "required", "int32"),
        "deviceInfo": (3, "required", "string"), "deviceBootTime": (4, "required", "int64"),
        "startTime": (5, "required", "int64"), "terminalTime": (6, "required", "int64"),
        "startLocation": (7, "required", "LatLon"), "rssItems": (8, "repeated", "RssItem"),
        "terminalLocation": (9, "optional", "LatLon"), "buildingName": (10, "optional", "string"),
        "floorLevel": (11, "optional", "int32"), "room": (12, "optional", "string"),
        "stepEvents": (13, "repeated", "int64"), "light": (14, "repeated", "SensorData1D"),
        "gyroscope": (15, "repeated", "SensorData3D"), "magnetic": (16, "repeated", "SensorData3D"),
        "acceleration": (17, "repeated", "SensorData3D"),
        "linearAcc": (18, "repeated", "SensorData3D"), "totalScans": (19, "optional", "int32"),
        "realStepNum": (20, "optional", "int32"), "extraOne": (21, "optional", "int32"),
        "extraTwo": (22, "optional", "string")},
}

_TYPES = {1: "double", 2: "float", 3: "int64", 5: "int32", 9: "string"}


def test_descriptor_matches_the_apps_field_table():
    from google.protobuf import descriptor_pb2

    proto = descriptor_pb2.FileDescriptorProto()
    DataPack.DESCRIPTOR.file.CopyToProto(proto)
    assert proto.package == "ca.mcmaster.ilos.protobuf"
    assert proto.syntax in ("", "proto2")
    assert proto.options.java_outer_classname == "ProtoData"
    assert {m.name for m in proto.message_type} == set(EXPECTED)
    labels = {1: "optional", 2: "required", 3: "repeated"}
    for m in proto.message_type:
        got = {f.name: (f.number, labels[f.label],
                        f.type_name.rsplit(".", 1)[-1] if f.type_name else _TYPES[f.type])
               for f in m.field}
        assert got == EXPECTED[m.name], m.name
    # proto2 repeated scalars are unpacked by default, as the app writes them
    step = next(f for m in proto.message_type if m.name == "DataPack" for f in m.field
                if f.name == "stepEvents")
    assert not step.options.packed


def test_committed_descriptor_is_what_protoc_compiles():
    pytest.importorskip("grpc_tools")
    from fpkit.schema.__main__ import compiled
    from fpkit.schema._ifcs_descriptor import SERIALIZED
    assert compiled() == SERIALIZED, (
        "fpkit/schema/_ifcs_descriptor.py is stale: run python -m fpkit.schema --write")


def test_messages_work_without_generated_code():
    import google.protobuf

    from fpkit import schema
    # the classes come from the descriptor pool of this runtime, whatever its version
    assert schema.DataPack.DESCRIPTOR.full_name == "ca.mcmaster.ilos.protobuf.DataPack"
    assert int(google.protobuf.__version__.split(".")[0]) >= 4
    m = schema.DataPack(macID="x", collectMode=1)
    assert schema.DataPack.FromString(m.SerializePartialToString()).macID == "x"


def test_round_trip_of_a_full_message():
    from tests.conftest import pack
    m = pack(3, n_steps=4, mode="path")
    again = DataPack.FromString(m.SerializeToString())
    assert again == m
    assert again.IsInitialized()
