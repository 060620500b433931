"""Bad inputs to the demonstration reader: each is one VideoFormatError naming the file and the problem.

No case may raise anything else (no MemoryError, no struct.error), allocate much, or hang; the
absurd-length cases are also run under tracemalloc to show the reader never allocates what a
corrupt length claims.
"""

from __future__ import annotations

import io
import random
import struct
import time
import tracemalloc

import pytest
import zstandard
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.writer import CompressionType, IndexType

from tests.reliability import mcap_cases as mc
from vlmimic_pipeline.io.mcap_video import MAX_RECORD_BYTES, DemoVideo, VideoFormatError

REF = mc.REFERENCE
FOOTER_AT = len(REF) - 8 - mc.FOOTER_BYTES
CHUNK_AT, CHUNK_LEN = mc.first(REF, Opcode.CHUNK)
META_AT, _ = mc.first(REF, Opcode.METADATA)
INDEX_AT, _ = mc.first(REF, Opcode.MESSAGE_INDEX)
DATA_END_AT, _ = mc.first(REF, Opcode.DATA_END)
SUMMARY_AT = mc.summary_start(REF)
CHUNK_CRC_AT = CHUNK_AT + 9 + 24          # after start time, end time, uncompressed size
BOUNDARIES = sorted({o for o, _, _ in mc.spans(REF)} | {FOOTER_AT, len(REF) - 8, len(REF) - 1})
RANDOM_OFFSETS = sorted(random.Random(9).sample(range(1, len(REF)), 12))


def expect_error(tmp_path, data: bytes, fragment: str | None, name: str = "bad.mcap") -> VideoFormatError:
    path = tmp_path / name
    path.write_bytes(data)
    with pytest.raises(VideoFormatError) as caught:
        DemoVideo(path)
    error = caught.value
    assert error.path == str(path) and str(error).startswith(f"{path}: ")
    assert "\n" not in str(error)
    if fragment is not None:
        assert fragment.lower() in error.reason.lower(), error.reason
    return error


def test_the_reference_video_is_valid(tmp_path):
    path = tmp_path / "ok.mcap"
    path.write_bytes(REF)
    video = DemoVideo(path)
    assert len(video) == mc.FRAMES and video.info.has_instances and video.instance_labels == {1: "block", 2: "plate"}


@pytest.mark.parametrize("offset", BOUNDARIES + RANDOM_OFFSETS)
def test_truncation_at_record_boundaries_and_random_offsets(tmp_path, offset, record_case):
    error = expect_error(tmp_path, REF[:offset], "truncated")
    if offset in (BOUNDARIES[0], RANDOM_OFFSETS[0], FOOTER_AT):
        kind = "a record boundary" if offset in BOUNDARIES else "a random offset"
        record_case("bad input", f"file truncated at {kind} (byte {offset} of {len(REF)}; "
                                 f"{len(BOUNDARIES)} boundaries and {len(RANDOM_OFFSETS)} random offsets tried)",
                    error.reason)


FLIPS = {
    "chunk data (compressed)": (CHUNK_AT + CHUNK_LEN // 2, "chunk at byte"),
    "chunk CRC field": (CHUNK_CRC_AT, "crc mismatch"),
    "chunk uncompressed-size field": (CHUNK_AT + 9 + 16, "chunk at byte"),
    "metadata record (a value)": (REF.index(b"test", META_AT), "data section crc mismatch"),
    "message index": (INDEX_AT + 12, "message_index record is corrupt"),
    "header record": (12, None),
    "DataEnd CRC": (DATA_END_AT + 9, "data section crc mismatch"),
    "summary (schema record)": (SUMMARY_AT + 40, "summary crc mismatch"),
    "summary (chunk index)": (mc.first(REF, Opcode.CHUNK_INDEX)[0] + 20, "summary crc mismatch"),
    "footer summary_start": (FOOTER_AT + 9, "summary"),
    "footer summary CRC": (FOOTER_AT + 25, "summary crc mismatch"),
    "opening magic": (2, "not an mcap file"),
    "closing magic": (len(REF) - 3, "truncated"),
}


@pytest.mark.parametrize("where", sorted(FLIPS))
def test_bit_flips(tmp_path, where, record_case):
    offset, fragment = FLIPS[where]
    error = expect_error(tmp_path, mc.flip(REF, offset), fragment)
    record_case("bad input", f"one bit flipped in the {where} (byte {offset})", error.reason)


def _zero(data: bytes, offset: int, size: int = 4) -> bytes:
    return mc.patch(data, offset, b"\x00" * size)


def _wrong_chunk_crc(data: bytes) -> bytes:
    (crc,) = struct.unpack_from("<I", data, CHUNK_CRC_AT)
    return mc.patch(data, CHUNK_CRC_AT, struct.pack("<I", crc ^ 0xDEADBEEF))


CRC_CASES = {
    "chunk CRC zeroed": (lambda: _zero(REF, CHUNK_CRC_AT), "carries no crc"),
    "chunk CRC wrong": (lambda: _wrong_chunk_crc(REF), "crc mismatch"),
    "summary CRC zeroed": (lambda: _zero(REF, FOOTER_AT + 25), "no summary crc"),
}


@pytest.mark.parametrize("case", sorted(CRC_CASES))
def test_zeroed_or_wrong_crcs(tmp_path, case, record_case):
    make, fragment = CRC_CASES[case]
    error = expect_error(tmp_path, make(), fragment)
    record_case("bad input", case, error.reason)


def test_unchunked_file_without_data_crc_is_refused(tmp_path, record_case):
    error = expect_error(tmp_path, mc.rewrite(REF, chunked=False, data_crcs=False), "no data-section crc")
    record_case("bad input", "messages outside chunks and the data-section CRC zeroed", error.reason)


def test_unchunked_file_with_a_flipped_message_byte_is_refused(tmp_path, record_case):
    data = mc.rewrite(REF, chunked=False, data_crcs=True)
    message_at, length = mc.first(data, Opcode.MESSAGE)
    error = expect_error(tmp_path, mc.flip(data, message_at + 9 + length - 3), "data section crc mismatch")
    record_case("bad input", "messages outside chunks, one message byte flipped", error.reason)


def test_corrupt_chunk_without_chunk_indexes_is_caught_although_the_mcap_library_misses_it(tmp_path, record_case):
    data = mc.rewrite(REF, compression=CompressionType.NONE, index_types=IndexType.NONE)
    chunk_at, length = mc.first(data, Opcode.CHUNK)
    bad = mc.flip(data, chunk_at + 9 + length - 40)     # inside the last message of the (uncompressed) chunk
    # the gap the issue names: mcap's SeekingReader with validate_crcs=True reads it without complaint
    assert make_reader(io.BytesIO(bad), validate_crcs=True).get_summary().chunk_indexes == []
    assert len(list(make_reader(io.BytesIO(bad), validate_crcs=True).iter_messages())) > 0
    error = expect_error(tmp_path, bad, "crc mismatch")
    record_case("bad input", "corrupt chunk in a file without chunk indexes (the mcap SeekingReader "
                             "with validate_crcs=True reads it silently)", error.reason)


def test_wrong_attachment_crc(tmp_path, record_case):
    data = mc.rewrite(REF, attachment=b"hello")
    at, length = mc.first(data, Opcode.ATTACHMENT)
    error = expect_error(tmp_path, mc.flip(data, at + 9 + length - 1), "attachment")
    record_case("bad input", "attachment with a wrong CRC", error.reason)


def _sparse(path, head: bytes, size: int, tail: bytes) -> None:
    with open(path, "wb") as out:
        out.write(head)
        out.seek(size - len(tail))
        out.write(tail)


def _record_claiming(length: int) -> bytes:
    return struct.pack("<BQ", Opcode.CHUNK, length)


ABSURD = {
    "top-level record length 2**63": (lambda: mc.patch(REF, CHUNK_AT + 1, struct.pack("<Q", 2**63)),
                                      "only"),
    "chunk uncompressed size 2**62": (lambda: mc.raw_file(mc.chunk_record(b"", uncompressed_size=2**62)),
                                      "over the"),
    "zstd frame larger than the chunk declares (decompression bomb)": (
        lambda: mc.raw_file(mc.chunk_record(b"\x00" * 64, compression="zstd",
                                            compressed=zstandard.compress(b"\x00" * (8 << 20)))), "more than"),
    "record length inside a chunk 2**60": (lambda: mc.raw_file(mc.chunk_record(mc.message_record(1, 2**60))),
                                           "more than the chunk holds"),
    "string length prefix 2**32-1 in a schema": (lambda: mc.raw_file(mc.schema_with_bad_string_length()),
                                                 "claims 4294967295 bytes"),
}


@pytest.mark.parametrize("case", sorted(ABSURD))
def test_absurd_lengths_allocate_nothing_big(tmp_path, case, record_case):
    make, fragment = ABSURD[case]
    data = make()
    tracemalloc.start()
    try:
        error = expect_error(tmp_path, data, fragment)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 16 << 20, f"peak {peak} bytes"
    record_case("bad input", f"absurd length: {case}", f"{error.reason} (peak Python allocation {peak >> 10} KiB)")


SPARSE_SIZE = 2 << 30


NO_SUMMARY_FOOTER = mc.raw_file()[-(mc.FOOTER_BYTES + 8):]      # footer with summary_start 0, then magic
SPARSE_LAYOUTS = {
    "all zeros": (b"", b"\x00", "not an mcap file"),
    "valid head and footer around a 2 GB hole": (REF[:CHUNK_AT], REF[FOOTER_AT:], "summary of"),
    "valid head, a 2 GB hole, a footer without summary": (REF[:CHUNK_AT], NO_SUMMARY_FOOTER,
                                                          "unknown record opcode 0x00"),
    "a chunk header claiming the 2 GB hole": (
        REF[:CHUNK_AT] + _record_claiming(SPARSE_SIZE - CHUNK_AT - 9 - len(NO_SUMMARY_FOOTER) - 100),
        NO_SUMMARY_FOOTER, f"over the {MAX_RECORD_BYTES}-byte limit"),
}


@pytest.mark.parametrize("layout", sorted(SPARSE_LAYOUTS))
def test_two_gigabyte_sparse_file_is_answered_quickly(tmp_path, layout, record_case):
    head, tail, fragment = SPARSE_LAYOUTS[layout]
    path = tmp_path / "sparse.mcap"
    _sparse(path, head, SPARSE_SIZE, tail)
    assert path.stat().st_size == SPARSE_SIZE and path.stat().st_blocks * 512 < (1 << 20)
    started = time.perf_counter()
    with pytest.raises(VideoFormatError) as caught:
        DemoVideo(path)
    seconds = time.perf_counter() - started       # reported, never asserted (shared CI machines)
    assert fragment.lower() in caught.value.reason.lower(), caught.value.reason
    record_case("bad input", f"2 GB sparse file: {layout}", f"{caught.value.reason} ({seconds:.3f} s)")


def _drop(topic):
    return mc.on_topic(topic, lambda item: None)


def _compression_unknown() -> bytes:
    return mc.raw_file(mc.chunk_record(b"", compression="brotli"))


CONTRACT = {
    "missing /camera/color": (lambda: mc.rewrite(REF, edit=_drop("/camera/color")), "missing required topic"),
    "missing /camera/depth": (lambda: mc.rewrite(REF, edit=_drop("/camera/depth")), "/camera/depth"),
    "missing /camera/calibration": (lambda: mc.rewrite(REF, edit=_drop("/camera/calibration")),
                                    "missing required topic(s) /camera/calibration"),
    "unknown depth encoding bayer_rggb8": (
        lambda: mc.rewrite(REF, edit=mc.on_topic("/camera/depth", mc.raw_image_encoding("bayer_rggb8"))),
        "unsupported encoding 'bayer_rggb8'"),
    "unknown colour format h264": (
        lambda: mc.rewrite(REF, edit=mc.on_topic("/camera/color", mc.compressed_image("h264"))),
        "unknown colour encoding 'h264'"),
    "colour says png but holds jpeg": (
        lambda: mc.rewrite(REF, edit=mc.on_topic("/camera/color", mc.compressed_image("png"))),
        "says format 'png' but holds jpeg"),
    "colour bytes that are no image": (
        lambda: mc.rewrite(REF, edit=mc.on_topic("/camera/color", mc.compressed_image("jpeg", lambda d: b"\x00" * 64))),
        "neither png nor jpeg"),
    "depth channel with message encoding cdr": (
        lambda: mc.rewrite(REF, edit=mc.on_topic("/camera/depth", lambda it: it[:4] + ("cdr",) + it[5:])),
        "message encoding 'cdr'"),
    "depth channel on the CompressedImage schema": (
        lambda: mc.rewrite(REF, edit=mc.on_topic("/camera/depth", lambda it: (it[0], "foxglove.CompressedImage")
                                                 + it[2:])), "has schema 'foxglove.compressedimage'"),
    "unknown chunk compression brotli": (_compression_unknown, "unknown compression 'brotli'"),
    "depth half the size of colour": (
        lambda: mc.rewrite(REF, edit=mc.on_topic("/camera/depth", mc.depth_resized)), "depth image size 16x12"),
    "colour half the size of depth and calibration": (
        lambda: mc.rewrite(REF, edit=mc.on_topic("/camera/color", mc.compressed_image("png", mc.small_png))),
        "colour image size 16x12"),
    "timestamps out of order (frames 1 and 2 swapped)": (lambda: mc.rewrite(REF, edit=mc.swap_stamps(1, 2)),
                                                        "timestamps out of order"),
    "duplicate timestamps (frame 1 stamped as frame 0)": (lambda: mc.rewrite(REF, edit=mc.restamp(1, 0)),
                                                        "timestamps out of order"),
    "colour frame without depth": (
        lambda: mc.rewrite(REF, edit=mc.on_topic("/camera/depth", lambda it: None if it[5] == mc.STAMPS[2] else it)),
        "no /camera/depth with the same log_time"),
}


@pytest.mark.parametrize("case", sorted(CONTRACT))
def test_contract_violations(tmp_path, case, record_case):
    make, fragment = CONTRACT[case]
    error = expect_error(tmp_path, make(), fragment)
    record_case("bad input", case, error.reason)


NOT_MCAP = {
    "empty file": (b"", "empty file"),
    "text file": (b"this is not an MCAP file\n" * 20, "not an mcap file"),
    "PNG image renamed .mcap": (b"\x89PNG\r\n\x1a\n" + b"\x00" * 100, "not an mcap file"),
    "random bytes": (random.Random(1).randbytes(4096), "not an mcap file"),
    "the 8-byte magic alone": (REF[:8], "truncated"),
    "magic, then zeros, then the closing magic": (REF[:8] + b"\x00" * 100 + REF[-8:], "footer"),
}


@pytest.mark.parametrize("case", sorted(NOT_MCAP))
def test_empty_and_non_mcap_files(tmp_path, case, record_case):
    data, fragment = NOT_MCAP[case]
    error = expect_error(tmp_path, data, fragment)
    record_case("bad input", case, error.reason)


def test_a_file_changed_after_opening_is_not_read_blindly(tmp_path, record_case):
    path = tmp_path / "ok.mcap"
    path.write_bytes(REF)
    video = DemoVideo(path)
    time.sleep(0.01)
    path.write_bytes(mc.flip(REF, CHUNK_AT + CHUNK_LEN // 2))
    with pytest.raises(VideoFormatError) as caught:
        list(video.frames())
    assert "changed" in caught.value.reason
    record_case("bad input", "file replaced between validation and frame decoding", caught.value.reason)
