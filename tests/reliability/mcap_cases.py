"""Builders of broken demonstration MCAPs, from one tiny valid video (32x24, 3 frames)."""

from __future__ import annotations

import io
import struct
import tempfile
import zlib
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Chunk, DataEnd, Footer, Header, Schema
from mcap.writer import CompressionType, IndexType
from mcap.writer import Writer as McapWriter

from vlmimic_pipeline.io.mcap_video import MCAP_MAGIC, DemoVideoWriter

WIDTH, HEIGHT, FRAMES = 32, 24, 3
K = np.array([[30.0, 0.0, 16.0], [0.0, 30.0, 12.0], [0.0, 0.0, 1.0]])
STAMPS = [1_000_000_000 + i * 100_000_000 for i in range(FRAMES)]
FOOTER_BYTES = 1 + 8 + 20


def write_tiny(path: Path, *, width: int = WIDTH, height: int = HEIGHT, frames: int = FRAMES, seed: int = 0) -> Path:
    """A valid §4.1 video with every channel (hand pose, aperture, instances, labels)."""
    rng = np.random.default_rng(seed)
    with DemoVideoWriter(path, width=width, height=height, K=K, fps=10.0, source="test") as writer:
        for i in range(frames):
            yy, xx = np.mgrid[0:height, 0:width]
            color = np.stack([(xx * 8 + i * 5) % 256, yy * 10, np.full_like(xx, 40 * i)], -1).astype(np.uint8)
            depth = rng.uniform(0.3, 2.5, size=(height, width)).astype(np.float32)
            instances = rng.integers(0, 3, size=(height, width)).astype(np.uint16)
            writer.add_frame(1_000_000_000 + i * 100_000_000, color, depth, np.eye(4),
                             hand_pose=[0.5, 0, 0.2 + 0.01 * i, 0, 0, 0, 1], hand_aperture_m=0.05, instances=instances)
        writer.set_instance_labels({1: "block", 2: "plate"})
    return path


def _build_reference() -> bytes:
    with tempfile.TemporaryDirectory() as folder:
        return write_tiny(Path(folder) / "tiny.mcap").read_bytes()


REFERENCE = _build_reference()


def spans(data: bytes) -> list[tuple[int, int, int]]:
    """(offset, opcode, length) of every top-level record before the footer's closing magic."""
    out, offset = [], len(MCAP_MAGIC)
    while offset < len(data) - len(MCAP_MAGIC):
        opcode, length = struct.unpack_from("<BQ", data, offset)
        out.append((offset, opcode, length))
        offset += 9 + length
    return out


def first(data: bytes, opcode: int) -> tuple[int, int]:
    """(offset, length) of the first top-level record with this opcode."""
    return next((o, n) for o, op, n in spans(data) if op == opcode)


def flip(data: bytes, offset: int, mask: int = 0x10) -> bytes:
    out = bytearray(data)
    out[offset] ^= mask
    return bytes(out)


def patch(data: bytes, offset: int, value: bytes) -> bytes:
    return data[:offset] + value + data[offset + len(value):]


def summary_start(data: bytes) -> int:
    return struct.unpack_from("<Q", data, len(data) - len(MCAP_MAGIC) - FOOTER_BYTES + 9)[0]


# ---- rewriting through the mcap writer ----------------------------------------------------------
Edit = Callable[[str, Schema | None, object, object], tuple | None]


def rewrite(src: bytes, *, edit: Edit | None = None, compression=CompressionType.ZSTD,
            index_types=IndexType.ALL, chunked: bool = True, data_crcs: bool = True, crcs: bool = True,
            metadata: bool = True, attachment: bytes | None = None) -> bytes:
    """Copy every message of ``src``; ``edit(topic, schema, channel, message)`` may return None (drop) or
    (topic, schema_name, schema_encoding, schema_data, message_encoding, log_time, data)."""
    out = io.BytesIO()
    writer = McapWriter(out, compression=compression, index_types=index_types, use_chunking=chunked,
                        enable_crcs=crcs, enable_data_crcs=data_crcs)
    writer.start(profile="", library="reliability-test")
    schema_ids: dict[tuple, int] = {}
    channel_ids: dict[tuple, int] = {}
    reader = make_reader(io.BytesIO(src))
    for schema, channel, message in reader.iter_messages(log_time_order=False):
        item = (channel.topic, schema.name, schema.encoding, schema.data, channel.message_encoding,
                message.log_time, message.data)
        if edit is not None:
            item = edit(channel.topic, schema, channel, message)
            if item is None:
                continue
        topic, schema_name, schema_encoding, schema_data, message_encoding, log_time, data = item
        schema_key = (schema_name, schema_encoding, schema_data)
        if schema_key not in schema_ids:
            schema_ids[schema_key] = writer.register_schema(schema_name, schema_encoding, schema_data)
        channel_key = (topic, message_encoding, schema_ids[schema_key])
        if channel_key not in channel_ids:
            channel_ids[channel_key] = writer.register_channel(topic, message_encoding, schema_ids[schema_key])
        writer.add_message(channel_ids[channel_key], log_time=log_time, data=data, publish_time=log_time)
    if metadata:
        for record in reader.iter_metadata():
            writer.add_metadata(record.name, dict(record.metadata))
    if attachment is not None:
        writer.add_attachment(0, 0, "notes.txt", "text/plain", attachment)
    writer.finish()
    return out.getvalue()


def unchanged(topic, schema, channel, message) -> tuple:
    return (topic, schema.name, schema.encoding, schema.data, channel.message_encoding, message.log_time, message.data)


def on_topic(wanted: str, change: Callable[[tuple], tuple | None]) -> Edit:
    def edit(topic, schema, channel, message):
        item = unchanged(topic, schema, channel, message)
        return change(item) if topic == wanted else item
    return edit


def replace_data(item: tuple, data: bytes) -> tuple:
    return item[:6] + (data,)


def depth_resized(item: tuple) -> tuple:
    """The depth image at half size, consistent in itself (width, height, step, bytes)."""
    raw = RawImage.FromString(item[6])
    half = np.zeros((raw.height // 2, raw.width // 2), dtype="<u2")
    raw.width, raw.height, raw.step, raw.data = half.shape[1], half.shape[0], half.shape[1] * 2, half.tobytes()
    return replace_data(item, raw.SerializeToString())


def raw_image_encoding(encoding: str) -> Callable[[tuple], tuple]:
    def change(item):
        raw = RawImage.FromString(item[6])
        raw.encoding = encoding
        return replace_data(item, raw.SerializeToString())
    return change


def compressed_image(fmt: str, payload: Callable[[bytes], bytes] = lambda data: data) -> Callable[[tuple], tuple]:
    def change(item):
        image = CompressedImage.FromString(item[6])
        image.format, image.data = fmt, payload(image.data)
        return replace_data(item, image.SerializeToString())
    return change


def small_png(_: bytes) -> bytes:
    return cv2.imencode(".png", np.zeros((HEIGHT // 2, WIDTH // 2, 3), np.uint8))[1].tobytes()


def swap_stamps(a: int, b: int) -> Edit:
    """Frames a and b exchange log times on every per-frame topic (file order stays as written)."""
    swap = {STAMPS[a]: STAMPS[b], STAMPS[b]: STAMPS[a]}

    def edit(topic, schema, channel, message):
        item = unchanged(topic, schema, channel, message)
        if topic == "/camera/calibration":
            return item
        return item[:5] + (swap.get(item[5], item[5]),) + item[6:]
    return edit


def restamp(frame: int, as_frame: int) -> Edit:
    """Every per-frame message of ``frame`` gets the log time of ``as_frame``."""
    def edit(topic, schema, channel, message):
        item = unchanged(topic, schema, channel, message)
        return item[:5] + (STAMPS[as_frame] if item[5] == STAMPS[frame] else item[5],) + item[6:]
    return edit


# ---- raw records ---------------------------------------------------------------------------------
def record(opcode: int, body: bytes) -> bytes:
    return struct.pack("<BQ", opcode, len(body)) + body


def _serialise(item) -> bytes:
    builder = RecordBuilder()
    item.write(builder)
    return builder.end()


def raw_file(*records: bytes, data_crc: bool = True) -> bytes:
    """magic, Header, the given records, DataEnd (CRC of all before it), a footer without summary, magic."""
    data = MCAP_MAGIC + _serialise(Header(profile="", library="raw")) + b"".join(records)
    crc = zlib.crc32(data) if data_crc else 0
    data += _serialise(DataEnd(data_section_crc=crc))
    return data + _serialise(Footer(summary_start=0, summary_offset_start=0, summary_crc=0)) + MCAP_MAGIC


def chunk_record(inner: bytes, *, compression: str = "", compressed: bytes | None = None,
                 uncompressed_size: int | None = None, crc: int | None = None) -> bytes:
    chunk = Chunk(compression=compression, data=inner if compressed is None else compressed,
                  message_start_time=0, message_end_time=2**63,
                  uncompressed_crc=zlib.crc32(inner) if crc is None else crc,
                  uncompressed_size=len(inner) if uncompressed_size is None else uncompressed_size)
    return _serialise(chunk)


def schema_with_bad_string_length() -> bytes:
    """A Schema record whose name claims 2**32 - 1 bytes."""
    body = struct.pack("<H", 1) + struct.pack("<I", 0xFFFFFFFF) + b"foxglove.RawImage"
    return record(Opcode.SCHEMA, body)


def message_record(channel_id: int, length_claim: int) -> bytes:
    """A Message record header claiming ``length_claim`` bytes, followed by a few."""
    return struct.pack("<BQ", Opcode.MESSAGE, length_claim) + struct.pack("<HIQQ", channel_id, 0, 0, 0)
