"""Per-frame instance masks as MCAP (foxglove.RawImage 16UC1 on `/segmentation/instances`)."""

from __future__ import annotations

import io

import numpy as np
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf.timestamp_pb2 import Timestamp
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import build_file_descriptor_set

TOPIC = "/segmentation/instances"


def mask_video_bytes(stamps_ns, masks, labels: dict[int, str]) -> bytes:
    """MCAP bytes holding one 16UC1 instance image per frame and the `instance_labels` metadata."""
    buffer = io.BytesIO()
    writer = Writer(buffer, compression=CompressionType.ZSTD, enable_crcs=True)
    writer.start(profile="", library="vlmimic-pipeline")
    schema = writer.register_schema(name=RawImage.DESCRIPTOR.full_name, encoding="protobuf",
                                    data=build_file_descriptor_set(RawImage).SerializeToString())
    channel = writer.register_channel(topic=TOPIC, message_encoding="protobuf", schema_id=schema)
    for stamp_ns, mask in zip(stamps_ns, masks):
        image = np.ascontiguousarray(mask, dtype="<u2")
        stamp = Timestamp(seconds=int(stamp_ns) // 10**9, nanos=int(stamp_ns) % 10**9)
        message = RawImage(timestamp=stamp, frame_id="camera", width=image.shape[1], height=image.shape[0],
                           encoding="16UC1", step=image.shape[1] * 2, data=image.tobytes())
        writer.add_message(channel, log_time=int(stamp_ns), publish_time=int(stamp_ns),
                           data=message.SerializeToString())
    writer.add_metadata("instance_labels", {str(k): v for k, v in labels.items()})
    writer.finish()
    return buffer.getvalue()


def read_mask_video(path) -> tuple[list[np.ndarray], dict[int, str]]:
    with open(path, "rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        masks = []
        for _, _, message in reader.iter_messages(topics=[TOPIC]):
            image = RawImage.FromString(message.data)
            masks.append(np.frombuffer(image.data, dtype="<u2").reshape(image.height, image.width))
        labels = {}
        for record in reader.iter_metadata():
            if record.name == "instance_labels":
                labels = {int(k): v for k, v in record.metadata.items()}
    return masks, labels

