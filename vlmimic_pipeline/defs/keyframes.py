"""Stage `keyframes`: ingest a video (raw_video) and choose its keyframes."""

import dagster as dg

from vlmimic_pipeline.defs.common import KeyframesConfig
from vlmimic_pipeline.defs.partitions import videos
from vlmimic_pipeline.defs.resources import VideoLibrary
from vlmimic_pipeline.grounding.keyframes import KeyframeConfig, select_keyframes
from vlmimic_pipeline.io.artifacts import ArtifactBundle
from vlmimic_pipeline.io.mcap_video import DemoVideo, VideoFormatError
from vlmimic_pipeline.io.records import VIDEO_FILE, open_video


@dg.asset(partitions_def=videos, group_name="keyframes", kinds={"mcap"}, code_version="raw-video-1")
def raw_video(context: dg.AssetExecutionContext, library: VideoLibrary) -> dg.Output:
    """The demonstration MCAP, validated (topics, sizes, stamps, CRCs) and copied into the artifact store."""
    path = library.path_for(context.partition_key)
    try:
        info = DemoVideo(path).info
    except VideoFormatError as error:
        raise dg.Failure(description=str(error), metadata={"path": str(path), "reason": error.reason}) from error
    doc = {"source_path": str(path), "frames": info.frames, "fps": info.fps, "width": info.width,
           "height": info.height, "channels": list(info.channels), "sha256": info.sha256, "source": info.source}
    return dg.Output(ArtifactBundle(files={VIDEO_FILE: path}, doc=doc),
                     metadata={"frames": info.frames, "fps": info.fps, "size": f"{info.width}x{info.height}",
                               "channels": ", ".join(info.channels), "sha256": info.sha256})


@dg.asset_check(asset=raw_video, blocking=True)
def raw_video_has_depth_and_calibration(raw_video) -> dg.AssetCheckResult:
    channels = set(raw_video.doc["channels"])
    missing = {"/camera/color", "/camera/depth", "/camera/calibration"} - channels
    return dg.AssetCheckResult(passed=not missing and raw_video.doc["frames"] > 1,
                               metadata={"missing": ", ".join(sorted(missing)), "frames": raw_video.doc["frames"]})


@dg.asset(partitions_def=videos, group_name="keyframes", kinds={"parquet"}, code_version="keyframes-1")
def keyframes(raw_video, config: KeyframesConfig) -> dg.Output:
    """Keyframes spread over the video's visual change, with JPEG thumbnails."""
    table = select_keyframes(open_video(raw_video), KeyframeConfig(**config.model_dump()))
    return dg.Output(ArtifactBundle(tables={"keyframes": table}),
                     metadata={"keyframes": len(table), "frames": dg.MetadataValue.json(table["frame"].tolist())})


@dg.asset_check(asset=keyframes, additional_ins={"raw_video": dg.AssetIn("raw_video")})
def keyframes_span_the_video(keyframes, raw_video) -> dg.AssetCheckResult:
    frames = keyframes.tables["keyframes"]["frame"].tolist()
    last = raw_video.doc["frames"] - 1
    return dg.AssetCheckResult(passed=bool(frames) and frames[0] == 0 and frames[-1] == last,
                               metadata={"first": frames[0] if frames else -1, "last": frames[-1] if frames else -1,
                                         "video_last_frame": last})
