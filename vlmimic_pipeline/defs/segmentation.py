"""Stage `segmentation`: interaction segments (markers, γ filter) and the subtasks they contain."""

import dagster as dg

from vlmimic_pipeline.defs.common import PerceptionResource, SegmentsConfig
from vlmimic_pipeline.defs.partitions import videos
from vlmimic_pipeline.defs.resources import ReasonerResource
from vlmimic_pipeline.grounding.observation import observe_video
from vlmimic_pipeline.grounding.segments import SegmentConfig, parse_segments
from vlmimic_pipeline.grounding.subtasks import recognize_subtasks
from vlmimic_pipeline.io.artifacts import ArtifactBundle
from vlmimic_pipeline.io.masks import mask_video_bytes
from vlmimic_pipeline.io.records import open_video
from vlmimic_pipeline.reasoning.queries import SubtaskRecognition


@dg.asset(partitions_def=videos, group_name="segmentation", kinds={"parquet", "mcap"}, code_version="segments-8")
def video_segments(raw_video, config: SegmentsConfig, perception: PerceptionResource) -> dg.Output:
    """Per-frame hand-object point-cloud distances, interaction markers and the segments kept after γ."""
    observation = observe_video(open_video(raw_video), perception.config())
    result = parse_segments(observation, SegmentConfig(**config.model_dump()))
    doc = {"frames": result.frames, "perception": result.perception, "kept": int(result.segments["kept"].sum()),
           "config": config.model_dump()}
    masks = mask_video_bytes(observation.stamps_ns, result.masks, result.mask_labels)
    return dg.Output(ArtifactBundle(tables={"distances": result.distances, "segments": result.segments},
                                    files={"masks.mcap": masks}, doc=doc),
                     metadata={"segments": len(result.segments), "kept": doc["kept"], "frames": result.frames,
                               "perception": result.perception})


@dg.asset_check(asset=video_segments)
def segments_found(video_segments) -> dg.AssetCheckResult:
    segments = video_segments.tables["segments"]
    return dg.AssetCheckResult(passed=bool(segments["kept"].any()),
                               metadata={"kept": int(segments["kept"].sum()), "dropped": int((~segments["kept"]).sum())})


@dg.asset(partitions_def=videos, group_name="segmentation", kinds={"parquet"},
          code_version=f"subtasks-5+{SubtaskRecognition.template_version()}")
def subtasks(raw_video, video_segments, perception: PerceptionResource, reasoner: ReasonerResource) -> dg.Output:
    """Per kept segment: a grasp and a manipulation subtask, each with description, master and slave."""
    observation = observe_video(open_video(raw_video), perception.config())
    segments = video_segments.tables["segments"]
    table = recognize_subtasks(observation, segments[segments["kept"]].reset_index(drop=True), reasoner.get())
    return dg.Output(ArtifactBundle(tables={"subtasks": table}),
                     metadata={"subtasks": len(table), "descriptions": dg.MetadataValue.json(table["description"].tolist())})


@dg.asset_check(asset=subtasks)
def subtasks_alternate_grasp_and_manipulation(subtasks) -> dg.AssetCheckResult:
    phases = subtasks.tables["subtasks"]["phase"].tolist()
    expected = ["grasp", "manipulation"] * (len(phases) // 2)
    return dg.AssetCheckResult(passed=bool(phases) and phases == expected, metadata={"phases": ", ".join(phases)})
