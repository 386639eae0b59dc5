"""The serialized ``FileDescriptorProto`` of ``ifcs.proto`` (what protoc embeds in generated
code). Written from the ``.proto`` by ``python -m fpkit.schema --write``; ``tests/io/test_schema.py``
compiles ``ifcs.proto`` with protoc and fails if this differs."""

SERIALIZED = (
    b'\n\nifcs.proto\x12\x19ca.mcmaster.ilos.protobuf"-\n\x06LatLon\x12\x10\n\x08latitude\x18\x01 '
    b'\x02(\x01\x12\x11\n\tlongitude\x18\x02 \x02(\x01"\xa1\x01\n\x07RssItem\x12\x0f\n\x07scanNum\x18\x01 \x02(\x05\x12\x11\n\ttimestamp'
    b'\x18\x02 \x02(\x03\x12\r\n\x05bssid\x18\x03 \x02(\t\x12\x0c\n\x04ssid\x18\x04 \x01(\t\x12\r\n\x05level\x18\x05 \x02(\x05\x12\x11\n\tfrequency\x18'
    b'\x06 \x01(\x05\x123\n\x08location\x18\x07 \x01(\x0b2!.ca.mcmaster.ilos.protobuf.LatLon"0\n\x0cSe'
    b'nsorData1D\x12\r\n\x05value\x18\x01 \x02(\x02\x12\x11\n\ttimestamp\x18\x02 \x02(\x03"B\n\x0cSensorData3D\x12\t\n\x01'
    b'x\x18\x01 \x02(\x02\x12\t\n\x01y\x18\x02 \x02(\x02\x12\t\n\x01z\x18\x03 \x02(\x02\x12\x11\n\ttimestamp\x18\x04 \x02(\x03"\xf3\x05\n\x08DataPack\x12\r\n'
    b'\x05macID\x18\x01 \x02(\t\x12\x13\n\x0bcollectMode\x18\x02 \x02(\x05\x12\x12\n\ndeviceInfo\x18\x03 \x02(\t\x12\x16\n\x0edeviceB'
    b'ootTime\x18\x04 \x02(\x03\x12\x11\n\tstartTime\x18\x05 \x02(\x03\x12\x14\n\x0cterminalTime\x18\x06 \x02(\x03\x128\n\rstartL'
    b'ocation\x18\x07 \x02(\x0b2!.ca.mcmaster.ilos.protobuf.LatLon\x124\n\x08rssItems\x18\x08 \x03'
    b'(\x0b2".ca.mcmaster.ilos.protobuf.RssItem\x12;\n\x10terminalLocation\x18\t \x01(\x0b'
    b'2!.ca.mcmaster.ilos.protobuf.LatLon\x12\x14\n\x0cbuildingName\x18\n \x01(\t\x12\x12\n\nflo'
    b"orLevel\x18\x0b \x01(\x05\x12\x0c\n\x04room\x18\x0c \x01(\t\x12\x12\n\nstepEvents\x18\r \x03(\x03\x126\n\x05light\x18\x0e \x03(\x0b2'"
    b".ca.mcmaster.ilos.protobuf.SensorData1D\x12:\n\tgyroscope\x18\x0f \x03(\x0b2'.ca."
    b"mcmaster.ilos.protobuf.SensorData3D\x129\n\x08magnetic\x18\x10 \x03(\x0b2'.ca.mcmas"
    b"ter.ilos.protobuf.SensorData3D\x12=\n\x0cacceleration\x18\x11 \x03(\x0b2'.ca.mcmast"
    b"er.ilos.protobuf.SensorData3D\x12:\n\tlinearAcc\x18\x12 \x03(\x0b2'.ca.mcmaster.i"
    b'los.protobuf.SensorData3D\x12\x12\n\ntotalScans\x18\x13 \x01(\x05\x12\x13\n\x0brealStepNum\x18\x14 \x01'
    b'(\x05\x12\x10\n\x08extraOne\x18\x15 \x01(\x05\x12\x10\n\x08extraTwo\x18\x16 \x01(\tB&\n\x19ca.mcmaster.ilos.proto'
    b'bufB\tProtoData'
)
