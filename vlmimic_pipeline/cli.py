"""The `vlmimic` command (DESIGN §8). `--json` prints one document on stdout; progress goes to stderr."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from vlmimic_pipeline.paths import DAGSTER_HOME, DATASETS


CONVERTED = DATASETS / "converted"      # demo MCAPs converted from other recording formats


class CommandError(Exception):
    """Bad input: one clear line, non-zero exit."""


def progress(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _quiet_imports() -> None:
    """pybullet prints its build time at import; keep stdout for --json documents and stderr for progress."""
    import ctypes

    libc = ctypes.CDLL(None)
    saved = {fd: os.dup(fd) for fd in (1, 2)}
    try:
        with open(os.devnull, "w") as null:
            for fd in saved:
                os.dup2(null.fileno(), fd)
            import pybullet  # noqa: F401
            libc.fflush(None)      # the message sits in C's stdio buffer until flushed
    finally:
        for fd, copy in saved.items():
            os.dup2(copy, fd)
            os.close(copy)


def _task_list(spec: str) -> list[str]:
    from vlmimic_pipeline.sim.tasks import task_ids

    known = task_ids()
    chosen = known if spec == "all" else [t.strip() for t in spec.split(",") if t.strip()]
    unknown = [t for t in chosen if t not in known]
    if unknown:
        raise CommandError(f"unknown task(s) {', '.join(unknown)}; known: {', '.join(known)}")
    return chosen


def _emit(document, as_json: bool, text: str) -> None:
    print(json.dumps(document, indent=1) if as_json else text)


# ---- commands ----------------------------------------------------------------------------------
def cmd_tasks(args) -> None:
    from vlmimic_pipeline.sim.tasks import get_task, task_ids

    tasks = [get_task(t) for t in task_ids()]
    document = [{"id": t.id, "description": t.description, "subtasks": list(t.subtasks), "horizon": t.horizon}
                for t in tasks]
    _emit(document, args.json, "\n".join(f"{t.id:24s} {t.horizon:6s} {t.description}" for t in tasks))


def cmd_demos(args) -> None:
    from vlmimic_pipeline.sim.demos import generate_demos, write_state_only_demos

    if args.state_only:
        paths = write_state_only_demos(_task_list(args.tasks), args.per_task, args.env, args.seed, Path(args.out),
                                       object_pool=args.object_pool, progress=progress)
        print(f"wrote {len(paths)} state-only obs-action datasets under {args.out}")
        return
    paths = generate_demos(_task_list(args.tasks), args.per_task, args.env, args.seed, Path(args.out),
                           object_pool=args.object_pool, progress=progress)
    print(f"wrote {len(paths)} demonstration videos under {args.out}")


def ground_video(video_path: Path, out: Path, reasoner_name: str, segmenter: str = "pixels",
                 hand: str = "gripper_icp") -> dict:
    """The grounding stages on one recording without Dagster; tables written under ``out``.

    A ROS 2 bag or a BundleSDF-style folder is first converted to the demo MCAP form under ``out``.
    """
    from vlmimic_pipeline.defs.resources import ReasonerResource
    from vlmimic_pipeline.grounding.observation import PerceptionConfig
    from vlmimic_pipeline.grounding.pipeline import ground
    from vlmimic_pipeline.io.artifacts import atomic_write_parquet
    from vlmimic_pipeline.io.convert import ingest_recording
    from vlmimic_pipeline.io.mcap_video import DemoVideo
    from vlmimic_pipeline.io.records import interactions_table

    reasoner = ReasonerResource.from_environment(reasoner_name).get()
    out.mkdir(parents=True, exist_ok=True)
    video = DemoVideo(ingest_recording(video_path, out))
    result = ground(video, PerceptionConfig(segmenter=segmenter, hand_pose=hand), reasoner,
                    progress=lambda stage, seconds: progress(f"{video_path.name}: {stage} ({seconds:.2f} s)"))
    task, segments, subtasks, interactions = result.task, result.segments, result.subtasks, result.interactions
    for name, table in {"keyframes": result.keyframes.drop(columns="jpeg"), "detections": task.detections,
                        "distances": segments.distances, "segments": segments.segments, "subtasks": subtasks,
                        "interactions": interactions_table(interactions), "hand": interactions.hand_track}.items():
        atomic_write_parquet(table, out / f"{name}.parquet")
    from vlmimic_pipeline.io.foxglove_export import export_grounding

    export_grounding(video.path, segments, interactions, out / "grounding.mcap")   # opens in Foxglove
    progress(f"{video_path.name}: grounding for Foxglove in {out / 'grounding.mcap'}")
    manipulation = subtasks.set_index("segment")
    rows = []
    for seg in segments.kept.itertuples():
        for sub in manipulation.loc[[seg.segment]].itertuples():
            rows.append({"start_frame": int(sub.start_frame), "end_frame": int(sub.end_frame), "phase": sub.phase,
                         "master": sub.master, "slave": sub.slave, "description": sub.description})
    return {"video": str(video_path), "instruction": task.answer.instruction,
            "objects": [o.model_dump() for o in task.answer.objects], "segments": rows,
            "perception": result.observation.perception, "hand": result.observation.hand_kind,
            "timings_s": result.timings_s}


def cmd_ground(args) -> None:
    from vlmimic_pipeline.io.mcap_video import VideoFormatError

    video = Path(args.video)
    if not video.exists():
        raise CommandError(f"{video}: no such file or folder")
    try:
        document = ground_video(video, Path(args.out), args.reasoner, args.segmenter, args.hand)
    except VideoFormatError as error:
        raise CommandError(str(error)) from None
    except ValueError as error:          # what grounding could not find in the video, said once
        raise CommandError(f"{video}: cannot be grounded: {error}") from None
    (Path(args.out) / "grounding.json").write_text(json.dumps(document, indent=1))
    _emit(document, args.json, f"{video.name}: {document['instruction']!r}, {len(document['segments'])} subtasks, "
                               f"perception {document['perception']}; tables in {args.out}")


def cmd_hands(args) -> None:
    from vlmimic_pipeline.io.mcap_video import VideoFormatError
    from vlmimic_pipeline.perception.hand_report import HandReportError, hand_report
    from vlmimic_pipeline.perception.human_hand import HandModelUnavailable

    video = Path(args.video)
    if not video.exists():
        raise CommandError(f"{video}: no such file")
    try:
        summary = hand_report(video, Path(args.out), progress=progress)
    except (HandReportError, VideoFormatError, HandModelUnavailable) as error:
        raise CommandError(str(error)) from None
    document = {key: summary[key] for key in ("video", "frames", "detected", "jitter_px", "gripper")}   # DESIGN §8
    _emit(document, args.json, f"{video.name}: hand in {summary['detected']}/{summary['frames']} frames, "
                               f"jitter median {summary['jitter_px']['median']:.2f} px, gripper {summary['gripper']}; "
                               f"contact sheet {summary['contact_sheet']}")


def ingest(video_dir: Path) -> list[str]:
    """Validate every recording under ``video_dir`` (converting ROS 2 bags and BundleSDF folders);
    quarantine the bad ones; partition keys of the good."""
    from vlmimic_pipeline.io.convert import find_recordings, ingest_recording
    from vlmimic_pipeline.io.ingest import quarantine, video_partition_key
    from vlmimic_pipeline.io.mcap_video import DemoVideo, VideoFormatError

    keys = []
    for original in find_recordings([video_dir]):
        try:
            path = ingest_recording(original, CONVERTED)
            DemoVideo(path)
        except VideoFormatError as error:
            target = quarantine(original, DATASETS / "quarantine", str(error))
            progress(f"error: {error} (moved to {target or 'quarantine by another process'})")
            continue
        key = video_partition_key(path)
        if key not in keys:
            keys.append(key)
    return keys


def _scenario_list(spec: str, video_dir: Path) -> list[str] | None:
    """Scenario keys to evaluate: "all", "demonstrated" (every environment of the videos' tasks, see
    `evaluation.scenarios.demonstrated_scenarios`), or "task@env,..."."""
    from vlmimic_pipeline.evaluation.scenarios import demonstrated_scenarios

    if spec == "all":
        return None
    if spec != "demonstrated":
        return [s.strip() for s in spec.split(",") if s.strip()]
    keys = demonstrated_scenarios(video_dir)
    if not keys:
        raise CommandError(f"{video_dir}: no video says which task it demonstrates; pass --scenarios task@env,...")
    return keys


def cmd_run(args) -> None:
    from vlmimic_pipeline.defs.resources import ReasonerResource, VideoLibrary
    from vlmimic_pipeline.defs.runner import GraphRunner, embedded_instance
    from vlmimic_pipeline.definitions import build_definitions

    video_dir = Path(args.videos)
    if not video_dir.is_dir():
        raise CommandError(f"{video_dir}: not a folder of videos")
    variant_names = [v.strip() for v in args.variants.split(",") if v.strip()]
    scenario_keys = _scenario_list(args.scenarios, video_dir)
    keys = ingest(video_dir)
    if not keys:
        raise CommandError(f"{video_dir}: no valid demonstration videos (*.mcap) found")
    defs = build_definitions(library=VideoLibrary(roots=[str(video_dir.resolve()), str(CONVERTED)]),
                             reasoner=ReasonerResource.from_environment(args.reasoner))
    instance = embedded_instance()
    started = time.perf_counter()
    try:
        summary = GraphRunner(defs, instance, progress).run_all(keys, variant_names, scenario_keys)
    except ValueError as error:        # an unknown variant
        raise CommandError(str(error)) from None
    progress(f"run finished in {time.perf_counter() - started:.1f} s: {len(summary.materialised)} asset partitions "
             f"materialised, {len(summary.up_to_date)} up to date, {len(summary.failed)} failed")
    print(json.dumps({"materialised": len(summary.materialised), "up_to_date": len(summary.up_to_date),
                      "failed": summary.failed, "dagster_runs": summary.dagster_run_ids}))
    if summary.failed:
        sys.exit(1)


def _load_bank():
    """(knowledge bank, its bundle) from the artifact store."""
    from vlmimic_pipeline.defs.runner import artifact_folder
    from vlmimic_pipeline.io.artifacts import load_bundle
    from vlmimic_pipeline.io.records import bank_from_bundle

    folder = artifact_folder("knowledge_bank")
    if not folder.exists():
        raise CommandError(f"{folder}: no knowledge bank yet; run `vlmimic run --videos DIR` first")
    try:
        bundle = load_bundle(folder)
        return bank_from_bundle(bundle), bundle
    except (KeyError, TypeError) as error:
        raise CommandError(f"{folder}: the knowledge bank was written by an older version ({error}); "
                           "run `vlmimic run --videos DIR` to rebuild it") from None


def cmd_evaluate(args) -> None:
    import pandas as pd

    from vlmimic_pipeline.adaptation.planning import adapt_skill
    from vlmimic_pipeline.defs.resources import ReasonerResource
    from vlmimic_pipeline.evaluation.episodes import (
        EpisodeConfig, evaluation_seeds, observe_scenario, run_trials, variant_skill,
    )
    from vlmimic_pipeline.evaluation.baselines import run_baseline_trials
    from vlmimic_pipeline.evaluation.report import build_report
    from vlmimic_pipeline.evaluation.tracking import log_evaluation
    from vlmimic_pipeline.evaluation.variants import get_variant, report_labels
    from vlmimic_pipeline.execution.skill_executor import ExecutionConfig
    from vlmimic_pipeline.io.artifacts import atomic_write_parquet
    from vlmimic_pipeline.reasoning.protocol import describe_reasoner

    try:
        variant = get_variant(args.variant)
    except ValueError as error:
        raise CommandError(str(error)) from None
    tasks = _task_list(args.tasks)
    (bank, bank_bundle) = _load_bank()
    reasoner = ReasonerResource.from_environment("geometric" if variant.baseline else variant.reasoner).get()
    config = EpisodeConfig(execution=ExecutionConfig(grasp_samples=variant.grasp_samples)).with_variant(variant)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    from vlmimic_pipeline.definitions import default_resources

    tracking = default_resources()["tracker"].config()
    tables, document = [], {"env": args.env, "variant": variant.name, "reasoner": describe_reasoner(reasoner),
                            "trials": args.trials, "tasks": {}}
    for task_id in tasks:
        if variant.baseline is not None:
            episodes = run_baseline_trials(variant.baseline, task_id, args.env, trials=args.trials, seed=args.seed,
                                           bank=bank, object_pool=args.object_pool,
                                           work_dir=DATASETS / "baselines", progress=progress)
        else:
            probe = evaluation_seeds(task_id, args.env, 1, args.seed)[0]
            _, objects, instruction = observe_scenario(task_id, args.env, probe, object_pool=args.object_pool)
            if variant.relearns:
                skill, _ = variant_skill(bank_bundle, variant, instruction, dict(sorted(objects.items())), reasoner)
            else:
                skill = adapt_skill(bank, instruction, dict(sorted(objects.items())), reasoner)
            episodes = run_trials(task_id, args.env, skill, config, trials=args.trials, seed=args.seed,
                                  variant=variant.name, object_pool=args.object_pool, progress=progress,
                                  reasoner=reasoner)
        log_evaluation(tracking, experiment="vlmimic-evaluate", run_name=f"{task_id}@{args.env}/{variant.name}",
                       episodes=episodes, params={"task": task_id, "env": args.env, "variant": variant.name,
                                                  "trials": args.trials, "seed": args.seed},
                       tags={"command": "vlmimic evaluate"})
        successes = int(episodes["success"].sum())
        document["tasks"][task_id] = {"successes": successes, "trials": len(episodes),
                                      "success_rate": successes / max(len(episodes), 1)}
        tables.append(episodes)
    episodes = pd.concat(tables, ignore_index=True)
    atomic_write_parquet(episodes, out / "episodes.parquet")
    build_report(episodes, out, context={"reasoner": describe_reasoner(reasoner), "perception": "privileged"},
                 **report_labels())
    document["overall"] = float(episodes["success"].mean())
    (out / "evaluation.json").write_text(json.dumps(document, indent=1))
    _emit(document, args.json, "\n".join(f"{t}: {v['successes']}/{v['trials']}" for t, v in document["tasks"].items())
          + f"\noverall {document['overall']:.2f}; report in {out}")


def cmd_variants(args) -> None:
    from vlmimic_pipeline.evaluation.variants import VARIANTS

    document = [v.model_dump() for v in VARIANTS.values()]
    _emit(document, args.json, "\n".join(f"{v.name:28s} {v.family:15s} {v.description}" for v in VARIANTS.values()))


def cmd_report(args) -> None:
    import shutil

    from vlmimic_pipeline.defs.runner import artifact_folder
    from vlmimic_pipeline.io.artifacts import load_bundle

    folder = artifact_folder("evaluation_report")
    if not folder.exists():
        raise CommandError(f"{folder}: no evaluation report yet; run `vlmimic run --videos DIR` first")
    bundle = load_bundle(folder)
    entry = bundle.doc.get("entry_file")
    if entry not in bundle.files:
        raise CommandError(f"{folder}: the stored report has no entry page {entry!r}; rematerialise evaluation_report")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for name in bundle.files:
        shutil.copyfile(bundle.file_path(name), out / name)
    plots = sorted(name for name in bundle.files if name.endswith(".png"))
    print(f"report: {(out / entry).resolve()} ({len(plots)} plot(s): {', '.join(plots)})")


def cmd_ui(args) -> None:
    import signal
    import subprocess

    from vlmimic_pipeline.defs.partitions import DEFAULT_VARIANTS
    from vlmimic_pipeline.defs.runner import embedded_instance, enable_variants

    enable_variants(embedded_instance(), DEFAULT_VARIANTS)   # evaluations need a variant partition to show
    env = {**os.environ, "DAGSTER_HOME": str(DAGSTER_HOME)}
    # each server in a process group of its own, so stopping it stops its children (webserver, daemon) too
    servers = [
        subprocess.Popen([sys.executable, "-m", "mlflow", "ui", "--host", "127.0.0.1", "--port", "5000",
                          "--backend-store-uri", f"sqlite:///{DAGSTER_HOME / 'mlflow.db'}"],
                         env=env, start_new_session=True),
        subprocess.Popen([sys.executable, "-m", "dagster", "dev", "-h", "127.0.0.1", "-p", "3000",
                          "-w", str(Path(__file__).resolve().parents[1] / "workspace.yaml")],
                         env=env, start_new_session=True),
    ]
    progress("MLflow UI on http://127.0.0.1:5000 ; Dagster UI on http://127.0.0.1:3000 (Ctrl-C stops both)")
    try:
        servers[1].wait()
    except KeyboardInterrupt:
        pass
    finally:
        for server in servers:
            if server.poll() is None:
                os.killpg(server.pid, signal.SIGINT)
        for server in servers:
            try:
                server.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(server.pid, signal.SIGKILL)


def parser() -> argparse.ArgumentParser:
    top = argparse.ArgumentParser(prog="vlmimic", description=__doc__)
    sub = top.add_subparsers(dest="command", required=True)
    p = sub.add_parser("tasks", help="the task registry")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=cmd_tasks)
    p = sub.add_parser("demos", help="record scripted demonstration videos")
    p.add_argument("--tasks", default="all")
    p.add_argument("--per-task", type=int, default=5)
    p.add_argument("--env", default="seen", choices=("seen", "unseen"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True)
    p.add_argument("--object-pool")
    p.add_argument("--state-only", action="store_true")
    p.set_defaults(run=cmd_demos)
    p = sub.add_parser("ground", help="grounding stages on one video, without Dagster")
    p.add_argument("video")
    p.add_argument("--out", required=True)
    p.add_argument("--reasoner", default="geometric")
    # a user's recording has only what an RGB-D camera gives: pixel-only perception unless told otherwise
    p.add_argument("--segmenter", default="pixels", help="pixels (colour and depth) or instances (privileged masks)")
    p.add_argument("--hand", default="gripper_icp",
                   help="hand tracker: gripper_icp (the gripper's mesh registered to the depth), human, "
                        "recorded (privileged /hand/pose)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=cmd_ground)
    p = sub.add_parser("hands", help="human-hand detection and retargeting on any video, for inspection")
    p.add_argument("video")
    p.add_argument("--out", required=True)
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=cmd_hands)
    p = sub.add_parser("run", help="materialise the whole graph on the embedded instance")
    p.add_argument("--videos", default=str(DATASETS / "demos"))
    p.add_argument("--reasoner", default="geometric")
    p.add_argument("--scenarios", default="demonstrated",
                   help="what to evaluate: demonstrated (the videos' tasks, every environment), all, or task@env,...")
    p.add_argument("--variants", default="default",
                   help="comma-separated evaluation variants (see `vlmimic variants`), e.g. default,videos_1")
    p.set_defaults(run=cmd_run)
    p = sub.add_parser("variants", help="the registered evaluation variants (ablations, baselines)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=cmd_variants)
    p = sub.add_parser("evaluate", help="evaluate learned skills in simulation")
    p.add_argument("--tasks", default="all")
    p.add_argument("--env", default="seen", choices=("seen", "unseen"))
    p.add_argument("--trials", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--variant", default="default")
    p.add_argument("--object-pool")
    p.add_argument("--out", default=str(DATASETS / "evaluation"))
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=cmd_evaluate)
    p = sub.add_parser("report", help="copy the evaluation report out of the artifact store")
    p.add_argument("--out", required=True)
    p.set_defaults(run=cmd_report)
    p = sub.add_parser("ui", help="Dagster UI and MLflow UI on 127.0.0.1")
    p.set_defaults(run=cmd_ui)
    return top


def main(argv: list[str] | None = None) -> None:
    args = parser().parse_args(argv)
    # One BLAS/OpenMP thread per process: the pipeline parallelises over processes, and library threads
    # on a busy machine made grounding 2-3x slower (bench/grounding.py). Child processes inherit it.
    for variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(variable, "1")
    _quiet_imports()
    try:
        args.run(args)
    except CommandError as error:
        print(f"vlmimic {args.command}: {error}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
