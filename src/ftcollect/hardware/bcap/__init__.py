"""DENSO b-CAP: the wire format (`protocol`). The client that opens sockets comes later."""

from ftcollect.hardware.bcap.protocol import (
    EOT,
    SOH,
    VT,
    Function,
    HResult,
    Packet,
    PacketReader,
    Variant,
    check_reply,
    decode_packet,
    decode_variant,
    encode_packet,
    encode_variant,
)

__all__ = ["EOT", "SOH", "VT", "Function", "HResult", "Packet", "PacketReader", "Variant", "check_reply",
           "decode_packet", "decode_variant", "encode_packet", "encode_variant"]
