import json
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from mcap_protobuf.decoder import DecoderFactory

from vlmimic_pipeline.geometry import pose_to_matrix
from vlmimic_pipeline.io.mcap_video import (
    DemoVideo,
    DemoVideoWriter,
    VideoFormatError,
    copy_without_ground_truth,
    read_ground_truth,
)

WIDTH, HEIGHT, FRAMES, FPS = 32, 24, 5, 10.0
K = np.array([[30.0, 0.0, 16.0], [0.0, 30.0, 12.0], [0.0, 0.0, 1.0]])
STAMPS = [1_000_000_000 + i * 100_000_000 for i in range(FRAMES)]
GROUND_TRUTH = {"task": "put_block_on_plate", "env": "seen", "seed": 3, "instruction": "put the block on the plate",
                "segments": [{"start_frame": 1, "end_frame": 3, "phase": "grasp", "master": "block", "slave": None}],
                "objects": [{"name": "block", "urdf": "cube.urdf", "poses": [[0.5, 0, 0.02, 0, 0, 0, 1]] * FRAMES}]}
LABELS = {1: "block", 2: "plate"}


def make_frames(seed: int = 0):
    rng = np.random.default_rng(seed)
    frames = []
    for i in range(FRAMES):
        yy, xx = np.mgrid[0:HEIGHT, 0:WIDTH]
        # Smooth colour survives JPEG; random depth checks the millimetre quantisation.
        color = np.stack([(xx * 8 + i * 5) % 256, yy * 10, np.full_like(xx, 40 * i)], -1).astype(np.uint8)
        depth = rng.uniform(0.3, 2.5, size=(HEIGHT, WIDTH)).astype(np.float32)
        depth[0, 0] = 0.0
        instances = rng.integers(0, 3, size=(HEIGHT, WIDTH)).astype(np.uint16)
        quaternion = np.array([0.1 * i, 0.8, -0.3, 0.5])
        camera = pose_to_matrix(np.r_[-0.2, -0.4, 1.0 + 0.01 * i, quaternion / np.linalg.norm(quaternion)])
        hand = np.array([0.5 + 0.01 * i, 0.0, 0.2, 0.0, 0.0, np.sin(0.1 * i), np.cos(0.1 * i)])
        frames.append(dict(color=color, depth=depth, instances=instances, camera=camera, hand=hand,
                           aperture=0.08 - 0.01 * i))
    return frames


def write_video(path: Path, frames, *, color_format="jpeg", ground_truth=True, labels=True) -> Path:
    with DemoVideoWriter(path, width=WIDTH, height=HEIGHT, K=K, fps=FPS, source="test",
                         color_format=color_format) as writer:
        for stamp, frame in zip(STAMPS, frames):
            writer.add_frame(stamp, frame["color"], frame["depth"], frame["camera"], hand_pose=frame["hand"],
                             hand_aperture_m=frame["aperture"], instances=frame["instances"])
        if labels:
            writer.set_instance_labels(LABELS)
        if ground_truth:
            writer.set_ground_truth(GROUND_TRUTH)
    return path


@pytest.fixture(scope="module")
def frames():
    return make_frames()


@pytest.fixture(scope="module")
def jpeg_video(tmp_path_factory, frames) -> Path:
    return write_video(tmp_path_factory.mktemp("video") / "demo.mcap", frames)


@pytest.mark.parametrize("color_format", ["jpeg", "png"])
def test_round_trip(tmp_path, frames, color_format):
    video = DemoVideo(write_video(tmp_path / "demo.mcap", frames, color_format=color_format))
    assert len(video) == FRAMES
    assert (video.info.width, video.info.height, video.info.fps, video.info.source) == (WIDTH, HEIGHT, FPS, "test")
    assert video.info.has_hand_pose and video.info.has_instances
    assert len(video.info.sha256) == 64
    np.testing.assert_allclose(video.K, K)
    assert video.instance_labels == LABELS
    assert video.stamps_ns().tolist() == STAMPS
    decoded = list(video.frames())
    assert [f.index for f in decoded] == list(range(FRAMES))
    for original, frame in zip(frames, decoded):
        assert frame.color.shape == (HEIGHT, WIDTH, 3) and frame.color.dtype == np.uint8
        error = np.abs(frame.color.astype(int) - original["color"].astype(int))
        if color_format == "png":
            assert error.max() == 0
        else:
            assert error.mean() < 6
        assert frame.depth_m.dtype == np.float32
        assert np.abs(frame.depth_m - original["depth"]).max() <= 0.0005 + 1e-6
        assert frame.depth_m[0, 0] == 0.0
        np.testing.assert_array_equal(frame.instances, original["instances"])
        np.testing.assert_allclose(frame.T_world_camera, original["camera"], atol=1e-9)
        np.testing.assert_allclose(frame.hand_pose, original["hand"], atol=1e-12)
        assert frame.hand_aperture_m == pytest.approx(original["aperture"])
        np.testing.assert_allclose(frame.K, K)
    assert read_ground_truth(video.path) == GROUND_TRUTH
    assert "ground_truth" not in video.metadata()
    assert video.metadata()["demo"]["units"] == "m"


@pytest.mark.parametrize("indices, expected", [([3], [3]), ([4, 0, 2, 2], [0, 2, 4]), ([], [])])
def test_frames_subset_in_index_order(jpeg_video, frames, indices, expected):
    video = DemoVideo(jpeg_video)
    got = list(video.frames(indices))
    assert [f.index for f in got] == expected
    for frame in got:
        assert frame.stamp_ns == STAMPS[frame.index]
        np.testing.assert_allclose(frame.hand_pose, frames[frame.index]["hand"])


@pytest.mark.parametrize("indices", [None, [1, 3]])
def test_chunk_reader_matches_the_mcap_reader(jpeg_video, indices):
    """frames() reads the validated chunks itself; the mcap reader (its fallback) must agree exactly."""
    direct = DemoVideo(jpeg_video)
    via_mcap = DemoVideo(jpeg_video)
    via_mcap._chunks = None               # the path taken for messages outside chunks
    pairs = list(zip(direct.frames(indices), via_mcap.frames(indices), strict=True))
    assert pairs
    for ours, theirs in pairs:
        assert (ours.index, ours.stamp_ns) == (theirs.index, theirs.stamp_ns)
        for name in ("color", "depth_m", "instances", "T_world_camera", "hand_pose", "K"):
            np.testing.assert_array_equal(getattr(ours, name), getattr(theirs, name))


def test_frame_index_out_of_range(jpeg_video):
    with pytest.raises(IndexError):
        DemoVideo(jpeg_video).frame(FRAMES)


def test_independent_decode_lists_design_topics(jpeg_video):
    with open(jpeg_video, "rb") as stream:
        reader = make_reader(stream, validate_crcs=True, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        schema_of = {ch.topic: summary.schemas[ch.schema_id] for ch in summary.channels.values()}
        assert {topic: schema.name for topic, schema in schema_of.items() if schema.encoding == "protobuf"} == {
            "/camera/color": "foxglove.CompressedImage", "/camera/depth": "foxglove.RawImage",
            "/camera/calibration": "foxglove.CameraCalibration", "/tf": "foxglove.FrameTransforms",
            "/hand/pose": "foxglove.PoseInFrame", "/camera/instances": "foxglove.RawImage"}
        assert schema_of["/hand/aperture"].encoding == "jsonschema"
        assert summary.chunk_indexes and all(ch.compression in ("zstd", "lz4") for ch in summary.chunk_indexes)
        counts = summary.statistics.channel_message_counts
        by_topic = {summary.channels[cid].topic: n for cid, n in counts.items()}
        assert by_topic["/camera/color"] == by_topic["/camera/depth"] == by_topic["/tf"] == FRAMES
        per_time: dict[int, set] = {}
        first_depth = first_tf = None
        for schema, channel, message, decoded in reader.iter_decoded_messages(
                topics=[t for t in schema_of if t != "/hand/aperture"]):
            assert message.publish_time == message.log_time
            per_time.setdefault(message.log_time, set()).add(channel.topic)
            if channel.topic == "/camera/depth" and first_depth is None:
                first_depth = decoded
            if channel.topic == "/tf" and first_tf is None:
                first_tf = decoded
        metadata = {record.name: record.metadata for record in reader.iter_metadata()}
    assert sorted(per_time) == STAMPS
    assert first_depth.encoding == "16UC1" and first_depth.step == 2 * WIDTH and first_depth.frame_id == "camera"
    transform = first_tf.transforms[0]
    assert (transform.parent_frame_id, transform.child_frame_id) == ("world", "camera")
    assert metadata["demo"] == {"source": "test", "fps": "10.0", "units": "m", "width": str(WIDTH),
                                "height": str(HEIGHT)}
    assert metadata["instance_labels"] == {"1": "block", "2": "plate"}
    assert json.loads(metadata["ground_truth"]["json"]) == GROUND_TRUTH


def test_copy_without_ground_truth_drops_only_that(jpeg_video, tmp_path):
    copy = tmp_path / "public.mcap"
    copy_without_ground_truth(jpeg_video, copy)
    assert read_ground_truth(copy) is None
    original, stripped = DemoVideo(jpeg_video), DemoVideo(copy)
    assert stripped.metadata() == original.metadata()
    assert stripped.info.channels == original.info.channels
    assert stripped.stamps_ns().tolist() == original.stamps_ns().tolist()
    for a, b in zip(original.frames(), stripped.frames()):
        np.testing.assert_array_equal(a.color, b.color)
        np.testing.assert_array_equal(a.depth_m, b.depth_m)


def test_failed_write_keeps_previous_file(tmp_path, frames):
    path = write_video(tmp_path / "demo.mcap", frames)
    before = path.read_bytes()
    with pytest.raises(RuntimeError):
        with DemoVideoWriter(path, width=WIDTH, height=HEIGHT, K=K, fps=FPS) as writer:
            writer.add_frame(0, frames[0]["color"], frames[0]["depth"], np.eye(4))
            raise RuntimeError("crash mid-recording")
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["demo.mcap"]


@pytest.mark.parametrize("bad", ["wrong_shape", "stamp_backwards"])
def test_writer_rejects_bad_frames(tmp_path, frames, bad):
    with pytest.raises(ValueError), DemoVideoWriter(tmp_path / "x.mcap", width=WIDTH, height=HEIGHT, K=K,
                                                    fps=FPS) as writer:
        writer.add_frame(10, frames[0]["color"], frames[0]["depth"], None)
        if bad == "wrong_shape":
            writer.add_frame(20, frames[0]["color"][:-1], frames[0]["depth"], None)
        else:
            writer.add_frame(5, frames[0]["color"], frames[0]["depth"], None)
    assert not (tmp_path / "x.mcap").exists()


def test_video_without_tf_has_no_camera_pose(tmp_path, frames):
    path = tmp_path / "no_tf.mcap"
    with DemoVideoWriter(path, width=WIDTH, height=HEIGHT, K=K, fps=FPS) as writer:
        writer.add_frame(1, frames[0]["color"], frames[0]["depth"], None)
    frame = DemoVideo(path).frame(0)
    assert frame.T_world_camera is None and frame.hand_pose is None and frame.instances is None
    assert DemoVideo(path).instance_labels == {}


def _without_topic(src: Path, dst: Path, topic: str) -> Path:
    with open(src, "rb") as stream, open(dst, "wb") as out:
        reader = make_reader(stream)
        writer = McapWriter(out, compression=CompressionType.ZSTD)
        writer.start()
        channels = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if channel.topic == topic:
                continue
            if channel.id not in channels:
                schema_id = writer.register_schema(schema.name, schema.encoding, schema.data)
                channels[channel.id] = writer.register_channel(channel.topic, channel.message_encoding, schema_id)
            writer.add_message(channels[channel.id], message.log_time, message.data, message.publish_time)
        writer.finish()
    return dst


def _corrupt_chunk(src: Path, dst: Path) -> Path:
    data = bytearray(src.read_bytes())
    data[len(data) // 3] ^= 0xFF  # inside the (compressed) chunk data
    dst.write_bytes(bytes(data))
    return dst


BAD_INPUTS = {
    "empty": (lambda src, dst: (dst.write_bytes(b""), dst)[1], "empty"),
    "text": (lambda src, dst: (dst.write_text("this is not an MCAP file\n" * 20), dst)[1], "not an mcap file"),
    "truncated": (lambda src, dst: (dst.write_bytes(src.read_bytes()[: src.stat().st_size // 2]), dst)[1],
                  "truncated"),
    "no_depth": (lambda src, dst: _without_topic(src, dst, "/camera/depth"), "/camera/depth"),
    "corrupt_chunk": (_corrupt_chunk, "crc"),
}


@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_bad_inputs_raise_video_format_error_naming_file(jpeg_video, tmp_path, case):
    make, reason = BAD_INPUTS[case]
    path = make(jpeg_video, tmp_path / f"{case}.mcap")
    with pytest.raises(VideoFormatError) as caught:
        DemoVideo(path)
    assert caught.value.path == str(path)
    assert str(caught.value).startswith(f"{path}: ")
    assert reason in caught.value.reason.lower()


def test_static_transform_applies_to_later_frames(tmp_path, frames):
    path = tmp_path / "static_tf.mcap"
    with DemoVideoWriter(path, width=WIDTH, height=HEIGHT, K=K, fps=FPS) as writer:
        for i, stamp in enumerate(STAMPS[:3]):
            writer.add_frame(stamp, frames[i]["color"], frames[i]["depth"], frames[0]["camera"] if i == 0 else None)
    poses = [frame.T_world_camera for frame in DemoVideo(path).frames()]
    for pose in poses:
        np.testing.assert_allclose(pose, frames[0]["camera"], atol=1e-9)
