"""Benchmark: MCAP read + decode of a demo (DemoVideo.frames) against the raw decode floor.

    nice .venv/bin/python bench/io_decode.py [VIDEO.mcap] [--repeat N]

The floor is what any reader of the same file must pay: decompressing its chunks (zstd/lz4, one
shot) plus decoding the colour images (cv2.imdecode + BGR->RGB) and turning depth/instance bytes
into arrays, with the payload bytes already extracted. DemoVideo.frames additionally parses
records and protobuf-decodes each message (the chunk CRCs were checked by the opening scan, and
frames() refuses a file whose size or mtime changed since). Target: frames() throughput >= 70 % of
the floor's. Opening (DemoVideo(path)) is timed apart: it validates the whole file, decompressing
and CRC-checking every chunk, which the floor does not pay; "open_plus_frames" puts the two together.

Profiled with cProfile (320x240, 75 frames): frames() went from 57 % to 73-77 % of the floor by
reading the validated chunks directly instead of through mcap's iter_messages (its per-record
stream parsing, log-time queue and second CRC pass), bisect instead of np.searchsorted on lists,
and in-place depth scaling; opening went from 51 ms to about 20 ms with one-shot zstd (bounded by
the frame's declared size) instead of a streaming reader, messages parsed in place and message
indexes checked by layout only. Writes figures to bench/results.json under "io_decode".
"""

from __future__ import annotations

import argparse
import zlib

import numpy as np
from demos import demo
from results import merge, ratio
from timing import best_of


def _raw_chunks(path) -> list:
    """The file's Chunk records, compressed, as stored."""
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    with open(path, "rb") as stream:
        return [r for r in StreamReader(stream, emit_chunks=True).records if isinstance(r, Chunk)]


def _decompress_all(chunks) -> int:
    import lz4.frame
    import zstandard

    zstd = zstandard.ZstdDecompressor()
    total = 0
    for chunk in chunks:
        if chunk.compression == "zstd":
            data = zstd.decompress(chunk.data, max_output_size=chunk.uncompressed_size)
        elif chunk.compression == "lz4":
            data = lz4.frame.decompress(chunk.data)
        else:
            data = chunk.data
        total += len(data)
    return total


def _payloads(path):
    """(colour image bytes, depth bytes, instance bytes, width, height) of every frame, extracted untimed."""
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
    from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
    from mcap.reader import make_reader

    colours, depths, instances, size = [], [], [], None
    with open(path, "rb") as stream:
        for schema, channel, message in make_reader(stream).iter_messages(
                topics=["/camera/color", "/camera/depth", "/camera/instances"]):
            if channel.topic == "/camera/color":
                colours.append(CompressedImage.FromString(message.data).data)
            else:
                raw = RawImage.FromString(message.data)
                size = (raw.width, raw.height)
                (depths if channel.topic == "/camera/depth" else instances).append(raw.data)
    return colours, depths, instances, size


def _decode_images(colours, depths, instances, size) -> int:
    import cv2

    width, height = size
    for data in colours:
        cv2.cvtColor(cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    for data in depths:
        np.frombuffer(data, "<u2").reshape(height, width).astype(np.float32) / np.float32(1000.0)
    for data in instances:
        np.frombuffer(data, "<u2").reshape(height, width).copy()
    return len(colours)


def main() -> None:
    from vlmimic_pipeline.io.mcap_video import DemoVideo

    parser = argparse.ArgumentParser()
    parser.add_argument("video", nargs="?")
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    path = args.video or demo("open_drawer", 1)

    chunks = _raw_chunks(path)
    payloads = _payloads(path)
    video = DemoVideo(path)
    frames = len(video)
    t_open, _ = best_of(args.repeat, lambda: DemoVideo(path))
    t_frames, _ = best_of(args.repeat, lambda: sum(1 for _ in video.frames()))
    t_decompress, raw_bytes = best_of(args.repeat, lambda: _decompress_all(chunks))
    t_images, _ = best_of(args.repeat, lambda: _decode_images(*payloads))
    t_crc, _ = best_of(args.repeat, lambda: [zlib.crc32(c.data) for c in chunks])
    floor = t_decompress + t_images
    figures = {
        "video": str(path), "frames": frames, "width": payloads[3][0], "height": payloads[3][1],
        "file_bytes": int(sum(len(c.data) for c in chunks)), "uncompressed_bytes": raw_bytes,
        "chunks": len(chunks), "repeat": args.repeat,
        "frames_s": t_frames, "open_validate_s": t_open,
        "floor_decompress_s": t_decompress, "floor_image_decode_s": t_images, "floor_s": floor,
        "crc32_compressed_s": t_crc,
        "frames_per_s": frames / t_frames, "floor_frames_per_s": frames / floor,
        # throughput fraction: floor time / our time (1.0 = as fast as the floor)
        "frames_vs_floor_throughput": ratio(floor, t_frames),
        "open_plus_frames_vs_floor_throughput": ratio(floor, t_open + t_frames),
        "target_throughput_fraction": 0.70,
    }
    figures["meets_target"] = figures["frames_vs_floor_throughput"] >= 0.70
    print(f"{path}: {frames} frames {payloads[3][0]}x{payloads[3][1]}, {len(chunks)} chunks, best of {args.repeat}")
    for name in ("frames_s", "open_validate_s", "floor_decompress_s", "floor_image_decode_s", "floor_s"):
        print(f"  {name:24s} {figures[name]:8.4f} s")
    print(f"  DemoVideo.frames: {figures['frames_per_s']:.0f} frames/s; floor {figures['floor_frames_per_s']:.0f} frames/s;"
          f" throughput {100 * figures['frames_vs_floor_throughput']:.0f} % of the floor (target 70 %);"
          f" open + frames {100 * figures['open_plus_frames_vs_floor_throughput']:.0f} %")
    print(f"wrote {merge('io_decode', figures)}")


if __name__ == "__main__":
    main()
