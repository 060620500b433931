import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from vlmimic_pipeline.geometry import pose_to_matrix
from vlmimic_pipeline.io.convert import convert_recording, recording_kind
from vlmimic_pipeline.io.folder_video import FolderFormatError, convert_folder
from vlmimic_pipeline.io.mcap_video import DemoVideo, VideoFormatError

W, H, FRAMES = 16, 12, 3
K = np.array([[12.0, 0.0, 8.0], [0.0, 12.5, 6.0], [0.0, 0.0, 1.0]])


def scene(i: int):
    yy, xx = np.mgrid[0:H, 0:W]
    rgb = np.stack([xx * 15, yy * 20, np.full_like(xx, 30 * i)], -1).astype(np.uint8)
    depth_mm = (400 + 50 * xx + 10 * yy + i).astype(np.uint16)
    depth_mm[0, 0] = 0
    mask = np.zeros((H, W), np.uint8)
    mask[3:8, 4 + i:10 + i] = 255
    return rgb, depth_mm, mask


def camera_pose(i: int) -> np.ndarray:
    q = np.array([0.1 * i, 0.8, -0.3, 0.5])
    return pose_to_matrix(np.r_[0.1 * i, -0.2, 1.0, q / np.linalg.norm(q)])


def write_folder(root: Path, *, frames=FRAMES, masks="all", poses=False, K_text=None) -> Path:
    """`masks`: 'all', 'first' (FoundationPose ships one) or None."""
    for name in ("rgb", "depth") + (("masks",) if masks else ()) + (("cam_in_world",) if poses else ()):
        (root / name).mkdir(parents=True, exist_ok=True)
    for i in range(frames):
        rgb, depth_mm, mask = scene(i)
        stem = f"{i:06d}"
        cv2.imwrite(str(root / "rgb" / f"{stem}.png"), rgb[:, :, ::-1])
        cv2.imwrite(str(root / "depth" / f"{stem}.png"), depth_mm)
        if masks == "all" or (masks == "first" and i == 0):
            cv2.imwrite(str(root / "masks" / f"{stem}.png"), mask)
        if poses:
            np.savetxt(root / "cam_in_world" / f"{stem}.txt", camera_pose(i))
    (root / "cam_K.txt").write_text(K_text if K_text is not None else "\n".join(" ".join(map(str, r)) for r in K))
    return root


@pytest.mark.parametrize("masks,poses", [("all", False), ("first", True), (None, False)])
def test_good_folder_round_trips(tmp_path, masks, poses):
    folder = write_folder(tmp_path / "rec", masks=masks, poses=poses)
    assert recording_kind(folder) == "folder"
    out = convert_recording(folder, tmp_path / "rec.mcap", fps=15.0)
    video = DemoVideo(out)
    assert len(video) == FRAMES and video.info.fps == 15.0
    np.testing.assert_allclose(video.K, K)
    assert video.instance_labels == ({1: "object"} if masks else {})
    for frame in video.frames():
        rgb, depth_mm, mask = scene(frame.index)
        np.testing.assert_array_equal(frame.color, rgb)                      # png in, png out: lossless
        assert np.abs(frame.depth_m - depth_mm / 1000.0).max() < 1e-6         # exact millimetres
        if masks == "all" or (masks == "first" and frame.index == 0):
            np.testing.assert_array_equal(frame.instances, (mask > 0).astype(np.uint16))
        else:
            assert frame.instances is None
        if poses:
            np.testing.assert_allclose(frame.T_world_camera, camera_pose(frame.index), atol=1e-9)
        else:
            assert frame.T_world_camera is None


def _drop(root, name):
    (root / name).unlink()


def _resize(root, name, size=(8, 6)):
    image = cv2.imread(str(root / name), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(root / name), cv2.resize(image, size, interpolation=cv2.INTER_NEAREST))


def _rewrite_depth(root, name, transform):
    image = cv2.imread(str(root / name), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(root / name), transform(image))


BAD_FOLDERS = [
    (lambda r: _drop(r, "depth/000002.png"), "frame counts do not match: 3 in rgb/, 2 in depth/ (rgb/000002 has no depth)"),
    (lambda r: _drop(r, "cam_K.txt"), "no cam_K.txt"),
    (lambda r: (r / "cam_K.txt").write_text("12 0 8 0 12 6 0 0"), "cam_K.txt must hold 9 numbers (3x3), found 8"),
    (lambda r: (r / "cam_K.txt").write_text("12 0 8 0 -12 6 0 0 1"), "not a pinhole intrinsic matrix"),
    (lambda r: (r / "cam_K.txt").write_text("12 0 8 0 12 60 0 0 1"), "principal point (8, 60) lies outside"),
    (lambda r: _resize(r, "depth/000001.png"), "depth image is 8x6, the first colour image is 16x12"),
    (lambda r: _resize(r, "masks/000002.png"), "mask image is 8x6"),
    (lambda r: _rewrite_depth(r, "depth/000001.png", lambda d: (d // 4).astype(np.uint8)),
     "depth must be a single-channel uint16 PNG in millimetres, got a uint8 image"),
    (lambda r: [_rewrite_depth(r, f"depth/{i:06d}.png", lambda d: (d // 1000).astype(np.uint16)) for i in range(3)],
     "values look like metres stored as integers"),
    (lambda r: (r / "rgb" / "000001.png").write_bytes(b"not a png"), "image does not decode"),
    (lambda r: cv2.imwrite(str(r / "masks" / "000009.png"), np.zeros((H, W), np.uint8)),
     "mask for a frame that has no colour image"),
]


@pytest.mark.parametrize("damage,message", BAD_FOLDERS, ids=[m[:40] for _, m in BAD_FOLDERS])
def test_bad_folders_give_one_clear_error(tmp_path, damage, message):
    folder = write_folder(tmp_path / "rec")
    damage(folder)
    out = tmp_path / "out.mcap"
    with pytest.raises(FolderFormatError) as caught:
        convert_recording(folder, out)
    assert message in str(caught.value)
    assert str(folder) in str(caught.value)          # names the folder or the file inside it
    assert isinstance(caught.value, VideoFormatError)
    assert not out.exists() and not list(tmp_path.glob(".out.mcap.*"))


@pytest.mark.parametrize("pose_text,message", [
    ("1 0 0 0\n0 1 0 0\n0 0 1 0", "16 numbers (4x4), found 12"),
    ("2 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1", "not a rigid transform"),
])
def test_bad_camera_pose_is_refused(tmp_path, pose_text, message):
    folder = write_folder(tmp_path / "rec", poses=True)
    (folder / "cam_in_world" / "000001.txt").write_text(pose_text)
    with pytest.raises(FolderFormatError, match=re.escape(message)):
        convert_folder(folder, tmp_path / "out.mcap")


def test_missing_camera_pose_is_refused(tmp_path):
    folder = write_folder(tmp_path / "rec", poses=True)
    (folder / "cam_in_world" / "000002.txt").unlink()
    with pytest.raises(FolderFormatError, match=r"1 frame\(s\) have no camera pose \(first: 000002.txt\)"):
        convert_folder(folder, tmp_path / "out.mcap")


def test_frames_are_ordered_naturally(tmp_path):
    folder = write_folder(tmp_path / "rec", frames=0, masks=None)
    for stem, i in (("frame2", 0), ("frame10", 1)):     # "frame10" sorts before "frame2" as text
        rgb, depth_mm, _ = scene(i)
        cv2.imwrite(str(folder / "rgb" / f"{stem}.png"), rgb[:, :, ::-1])
        cv2.imwrite(str(folder / "depth" / f"{stem}.png"), depth_mm)
    video = DemoVideo(convert_folder(folder, tmp_path / "o.mcap").path)
    np.testing.assert_array_equal(video.frame(1).color, scene(1)[0])


def test_demo_mcap_passes_through_unchanged(tmp_path):
    demo = convert_folder(write_folder(tmp_path / "rec"), tmp_path / "demo.mcap").path
    assert recording_kind(demo) == "demo"
    assert convert_recording(demo, demo) == demo
    copy = convert_recording(demo, tmp_path / "copy.mcap")
    assert copy.read_bytes() == demo.read_bytes()


def test_find_and_ingest_recordings(tmp_path):
    from tests.io.test_ros2 import write_bag
    from vlmimic_pipeline.io.convert import find_recordings, ingest_recording

    incoming = tmp_path / "incoming"
    folder = write_folder(incoming / "scan" / "bundle")
    bag = write_bag(incoming / "bag" / "bag_0.mcap").parent
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    demo = convert_folder(write_folder(tmp_path / "other"), incoming / "demo.mcap").path
    (incoming / ".converted").mkdir()
    (incoming / ".converted" / "old.mcap").write_bytes(b"hidden")
    assert find_recordings([incoming]) == sorted([folder, bag, demo])

    converted = incoming / ".converted"
    assert ingest_recording(demo, converted) == demo
    first = ingest_recording(folder, converted)
    assert first == converted / "bundle.mcap" and len(DemoVideo(first)) == FRAMES
    again = ingest_recording(folder, converted)                     # reused, not converted again
    assert again == first and again.stat().st_mtime_ns == first.stat().st_mtime_ns
    video = DemoVideo(ingest_recording(bag, converted))
    assert video.info.source == "ros2:bag" and len(video) == 4


def test_conversion_is_deterministic(tmp_path):
    """Partition keys hash the converted file: converting the same recording twice gives the same bytes."""
    folder = write_folder(tmp_path / "rec", poses=True)
    a = convert_folder(folder, tmp_path / "a.mcap").path
    b = convert_folder(folder, tmp_path / "b.mcap").path
    assert a.read_bytes() == b.read_bytes()
