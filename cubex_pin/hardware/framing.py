"""Frames on the wire: COBS, CRC-16/CCITT-FALSE, encoding, decoding, the streaming decoder.

A frame is::

    0x00 | COBS( version | type | payload | crc ) | 0x00

with the CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no
final XOR; check value 0x29B1) of version, type and payload, little-endian.
COBS (Cheshire & Baker, "Consistent Overhead Byte Stuffing", IEEE/ACM Trans.
Networking 7(2), 1999) removes every 0x00 from the body at a cost of exactly
one byte for bodies up to 254 bytes, so 0x00 marks frame boundaries and a
receiver resynchronizes at the next one.

:class:`FrameDecoder` never raises on bad input: it counts what it rejects
(:class:`DecoderStats`) and delivers only frames whose COBS, CRC, version,
type, length and field ranges are all valid.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import ClassVar

from ..errors import ParameterError, ProtocolError
from .codes import PROTOCOL_MAJOR, PROTOCOL_VERSION, VERSION_BYTE, FrameRejected, MsgType
from .messages import MESSAGE_CLASSES, Message

# ------------------------------------------------------------------ frame layout
DELIMITER = b"\x00"
HEADER_BYTES = 2  # version, type
CRC_BYTES = 2
MAX_BODY_BYTES = 254  # the largest body COBS encodes with exactly one overhead byte
MAX_PAYLOAD_BYTES = MAX_BODY_BYTES - HEADER_BYTES - CRC_BYTES
MAX_ENCODED_BYTES = MAX_BODY_BYTES + 1  # between two delimiters
MAX_WIRE_BYTES = MAX_ENCODED_BYTES + 2  # with both delimiters

CRC_INIT = 0xFFFF
CRC_POLY = 0x1021


# ------------------------------------------------------------------ CRC, COBS
def _crc_table() -> tuple[int, ...]:
    # Byte-wise table of the MSB-first shift register: entry b is the CRC
    # register after shifting in b with a zero register, which is what the
    # update crc' = (crc << 8) ^ T[(crc >> 8) ^ byte] needs.
    table = []
    for byte in range(256):
        reg = byte << 8
        for _ in range(8):
            reg = ((reg << 1) ^ CRC_POLY) if reg & 0x8000 else (reg << 1)
        table.append(reg & 0xFFFF)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc16_ccitt_false(data: bytes, crc: int = CRC_INIT) -> int:
    """CRC-16/CCITT-FALSE of ``data``.

    Width 16, poly 0x1021, init 0xFFFF, input and output not reflected, no
    final XOR; the check value (CRC of ASCII "123456789") is 0x29B1
    (Williams' parameter model, as catalogued by Greg Cook's "Catalogue of
    parametrised CRC algorithms", entry CRC-16/IBM-3740 a.k.a. CCITT-FALSE).

    Parameters
    ----------
    data : bytes
    crc : int
        Running value, to continue a CRC over several pieces.
    """
    table = _CRC_TABLE
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ table[(crc >> 8) ^ byte]
    return crc


def cobs_encode(data: bytes) -> bytes:
    """COBS-encode ``data`` (no delimiter appended); the result contains no 0x00.

    Each zero-free run is sent as a code byte (run length + 1) and the run; a
    code < 0xFF implies a 0x00 after its run, except at the very end.  Runs of
    254 bytes use code 0xFF, which implies no 0x00, and a 0xFF block that ends
    the data is not followed by a code byte (the convention of Cheshire &
    Baker and of Wikipedia's examples).  The output is len(data) + 1 bytes for
    len(data) <= 254, at most len(data) + ceil(len(data)/254) + 1 in general.
    """
    out = bytearray()
    pieces = bytes(data).split(b"\x00")
    last = len(pieces) - 1
    for k, piece in enumerate(pieces):
        full, rest = divmod(len(piece), 254)
        for j in range(full):
            out.append(0xFF)
            out += piece[254 * j:254 * (j + 1)]
        if k < last or rest or not full:
            # A zero follows this run (k < last), or a partial or empty run
            # ends the data; only a run ending on a full 0xFF block needs no code.
            out.append(rest + 1)
            out += piece[254 * full:]
    return bytes(out)


def cobs_decode(encoded: bytes) -> bytes:
    """Invert :func:`cobs_encode` (input without delimiters).

    Raises
    ------
    ProtocolError
        ``encoded`` is empty, contains a 0x00, or a code byte points past its end.
    """
    data = bytes(encoded)
    n = len(data)
    if n == 0:
        raise ProtocolError("COBS block of 0 bytes: expected at least one code byte")
    out = bytearray()
    i = 0
    while i < n:
        code = data[i]
        if code == 0:
            raise ProtocolError(f"COBS code byte 0x00 at offset {i}: expected 0x01..0xFF")
        end = i + code
        if end > n:
            raise ProtocolError(
                f"COBS code 0x{code:02X} at offset {i} needs {code - 1} bytes, "
                f"only {n - i - 1} left")
        run = data[i + 1:end]
        if 0 in run:
            raise ProtocolError(f"COBS run at offset {i + 1} contains 0x00: expected none")
        out += run
        i = end
        if code < 0xFF and i < n:
            out.append(0)
    return bytes(out)


def wire_size(message_type: MsgType | int) -> int:
    """Bytes one frame of this type occupies on the wire, both delimiters included."""
    cls = MESSAGE_CLASSES.get(int(message_type))
    if cls is None:
        raise ParameterError(f"message type {message_type!r}: expected one of "
                             f"{[t.name for t in MsgType]}")
    # body + one COBS overhead byte (body <= 254) + two delimiters
    return HEADER_BYTES + cls.payload_size() + CRC_BYTES + 1 + 2


# ------------------------------------------------------------------ frames
def encode_frame(message: Message) -> bytes:
    """The wire bytes of one message: ``00 | COBS(version type payload crc) | 00``."""
    cls = MESSAGE_CLASSES.get(getattr(type(message), "TYPE", -1))
    if cls is None or not isinstance(message, cls):
        raise ParameterError(f"message = {message!r}: expected one of "
                             f"{[c.__name__ for c in MESSAGE_CLASSES.values()]}")
    body = bytes((VERSION_BYTE, message.TYPE)) + message.pack()
    body += crc16_ccitt_false(body).to_bytes(2, "little")
    return DELIMITER + cobs_encode(body) + DELIMITER


def _decode_body(body: bytes) -> tuple[Message, int]:
    """(message, version byte) of a COBS-decoded body; FrameRejected names the failed check."""
    if len(body) < HEADER_BYTES + CRC_BYTES:
        raise FrameRejected("length_errors",
                            f"frame body of {len(body)} bytes: expected at least "
                            f"{HEADER_BYTES + CRC_BYTES} (version, type, CRC)")
    received = int.from_bytes(body[-CRC_BYTES:], "little")
    computed = crc16_ccitt_false(body[:-CRC_BYTES])
    if received != computed:
        raise FrameRejected("crc_errors",
                            f"CRC 0x{received:04X} received, 0x{computed:04X} computed")
    version, type_id = body[0], body[1]
    major, minor = version >> 4, version & 0x0F
    if major != PROTOCOL_MAJOR and type_id != MsgType.HELLO:
        raise FrameRejected("version_errors",
                            f"frame of protocol {major}.{minor}: expected major {PROTOCOL_MAJOR}",
                            version)
    cls = MESSAGE_CLASSES.get(type_id)
    if cls is None:
        raise FrameRejected("unknown_type_errors",
                            f"message type 0x{type_id:02X}: expected one of "
                            + ", ".join(f"0x{t:02X}" for t in MESSAGE_CLASSES), version)
    newer = (major, minor) > PROTOCOL_VERSION  # may have appended fields
    try:
        return cls.unpack(body[HEADER_BYTES:-CRC_BYTES], allow_trailing=newer), version
    except FrameRejected as exc:
        exc.version = version
        raise


def decode_frame(frame: bytes) -> Message:
    """Decode one frame (the bytes between delimiters; surrounding 0x00 are stripped).

    Raises
    ------
    ProtocolError
        Bad COBS, CRC, version, type, length or field; or more than one frame.
    """
    encoded = bytes(frame).strip(DELIMITER)
    if DELIMITER in encoded:
        raise ProtocolError("frame contains a 0x00 delimiter inside: expected exactly one frame")
    if len(encoded) > MAX_ENCODED_BYTES:
        raise ProtocolError(f"frame of {len(encoded)} encoded bytes: expected at most "
                            f"{MAX_ENCODED_BYTES}")
    return _decode_body(cobs_decode(encoded))[0]


@dataclass
class DecoderStats:
    """What a :class:`FrameDecoder` has seen; every rejected frame increments one error counter.

    ``bytes_discarded`` counts the encoded bytes of rejected frames and the
    bytes dropped while skipping an oversize frame, delimiters excluded.
    ``empty_frames`` (two delimiters in a row) is normal: every frame starts
    with one.
    """

    bytes_received: int = 0
    frames_ok: int = 0
    empty_frames: int = 0
    cobs_errors: int = 0
    crc_errors: int = 0
    length_errors: int = 0
    unknown_type_errors: int = 0
    version_errors: int = 0
    field_errors: int = 0
    oversize_frames: int = 0
    bytes_discarded: int = 0

    ERROR_COUNTERS: ClassVar[tuple[str, ...]] = (
        "cobs_errors", "crc_errors", "length_errors", "unknown_type_errors",
        "version_errors", "field_errors", "oversize_frames")

    @property
    def errors(self) -> int:
        """Frames rejected, all causes."""
        return sum(getattr(self, name) for name in self.ERROR_COUNTERS)

    def as_dict(self) -> dict[str, int]:
        # dataclasses.fields, not __dataclass_fields__, which also lists ERROR_COUNTERS
        return {f.name: getattr(self, f.name) for f in fields(self)}


class FrameDecoder:
    """Streaming decoder: bytes in, valid messages out, never raises on bad input.

    Bytes are buffered up to a 0x00 delimiter, then the frame is COBS-decoded
    and checked (CRC, version, type, length, fields); a frame failing any check
    is dropped and counted in :attr:`stats`, and decoding resumes after the
    delimiter.  The buffer never exceeds :data:`MAX_ENCODED_BYTES`: a longer
    run without delimiter is dropped (``oversize_frames``) up to the next 0x00.

    Attributes
    ----------
    stats : DecoderStats
    peer_version : tuple of int or None
        (major, minor) of the last frame that passed its CRC check.
    """

    def __init__(self) -> None:
        self.stats = DecoderStats()
        self.peer_version: tuple[int, int] | None = None
        self._buf = bytearray()
        self._skipping = False  # inside an oversize frame, until the next delimiter

    def reset(self) -> None:
        """Forget a partial frame (e.g. after reopening the port); the counters stay."""
        self._buf.clear()
        self._skipping = False

    def feed(self, data: bytes) -> list[Message]:
        """Consume received bytes; return the messages completed by them, in order."""
        data = bytes(memoryview(data))
        stats = self.stats
        stats.bytes_received += len(data)
        out: list[Message] = []
        buf = self._buf
        start, n = 0, len(data)
        while start < n:
            end = data.find(0, start)
            stop = n if end < 0 else end
            if self._skipping:
                stats.bytes_discarded += stop - start
            elif len(buf) + stop - start > MAX_ENCODED_BYTES:
                stats.oversize_frames += 1
                stats.bytes_discarded += len(buf) + stop - start
                buf.clear()
                self._skipping = True
            else:
                buf += data[start:stop]
            if end < 0:
                break
            if self._skipping:
                self._skipping = False
            elif buf:
                message = self._frame(bytes(buf))
                buf.clear()
                if message is not None:
                    out.append(message)
            else:
                stats.empty_frames += 1
            start = end + 1
        return out

    def _frame(self, encoded: bytes) -> Message | None:
        stats = self.stats
        try:
            body = cobs_decode(encoded)
        except ProtocolError:
            stats.cobs_errors += 1
            stats.bytes_discarded += len(encoded)
            return None
        try:
            message, version = _decode_body(body)
        except FrameRejected as exc:
            setattr(stats, exc.counter, getattr(stats, exc.counter) + 1)
            stats.bytes_discarded += len(encoded)
            if exc.version is not None:  # passed its CRC: the peer did send this version
                self.peer_version = (exc.version >> 4, exc.version & 0x0F)
            return None
        stats.frames_ok += 1
        self.peer_version = (version >> 4, version & 0x0F)
        return message


__all__ = [
    "CRC_BYTES", "CRC_INIT", "CRC_POLY", "DELIMITER", "DecoderStats", "FrameDecoder",
    "HEADER_BYTES", "MAX_BODY_BYTES", "MAX_ENCODED_BYTES", "MAX_PAYLOAD_BYTES", "MAX_WIRE_BYTES",
    "cobs_decode", "cobs_encode", "crc16_ccitt_false", "decode_frame", "encode_frame",
    "wire_size",
]
