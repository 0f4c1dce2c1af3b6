"""rcm_host: a pure-Python host for the RCM controller's link protocol
(docs/PROTOCOL.md): postcard messages, CRC-32 + COBS serial frames, keyed-BLAKE2s
envelopes, and a :class:`Session`."""

from .auth import HostAuthenticator, key_from_hex, plain_host, sealed_host
from .framing import DEVICE_FRAME_MAX, HOST_FRAME_MAX, FrameDecoder, crc32, encode_frame
from .messages import *  # noqa: F401,F403
from .messages import PROTOCOL_VERSION, SCHEMA_HASH, encode_host_message, decode_device_message
from .session import (
    DeviceRebooted,
    KeyMismatch,
    LinkClosed,
    NackError,
    NoAnswer,
    PoseReply,
    Session,
    SessionError,
)

__version__ = "0.1.0"
