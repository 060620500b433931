"""The evaluation report: paper-style success tables and plots as HTML and Markdown.

Input is the episode table (one row per simulated episode; see ``EPISODE_COLUMNS``). The HTML
is self-contained apart from the PNG plots written next to it.
"""

from __future__ import annotations

import html
import io
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from vlmimic_pipeline.io.artifacts import atomic_write_bytes

EPISODE_COLUMNS = ("task", "env", "variant", "seed", "success", "failure_reason",
                   "planning_time_s", "steps", "attempts", "reasoner", "perception")
DEFAULT_TITLE = "VLMimic pipeline — evaluation report"
HTML_NAME, MARKDOWN_NAME = "index.html", "report.md"
SUCCESS_PLOT, PLANNING_PLOT = "success_rate.png", "planning_time.png"
VIDEOS_PLOT = "success_vs_videos.png"
# The VLMimic paper's headline success rates (Chen et al., NeurIPS 2024, with GPT-4V), as quoted in
# this project's issue 7. They come from other benchmarks (RLBench; the authors' real-world tasks)
# and are shown beside this benchmark's figures for orientation only.
PUBLISHED = (("overall, seen", "RLBench (simulation)", 0.76), ("overall, seen", "real world", 0.76),
             ("overall, unseen", "real world", 0.71), ("long-horizon", "real world", 0.50))
ENV_ORDER = ("seen", "unseen")
MISSING = "—"

REASONER_NOTES = {
    "geometric": "geometric — the offline geometric reasoner is a classical rule/geometry method "
                 "(clustering, primitive fitting, rule-based labels) answering from the structured "
                 "numbers alone; it is not a VLM, so these are not VLM results.",
}
PERCEPTION_NOTES = {
    "privileged": "privileged — the demonstrations' recorded gripper pose and instance masks were "
                  "used instead of estimating them from the images.",
    "pixels": "pixels — gripper pose and object masks were estimated from the RGB-D images.",
}


# ---------------------------------------------------------------------------------------------
# statistics


def wilson_interval(successes: int, trials: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion (95 % by default); (0, 1) with no trials."""
    if trials <= 0:
        return 0.0, 1.0
    if not 0 <= successes <= trials:
        raise ValueError(f"successes {successes} not within 0..{trials}")
    p_hat = successes / trials
    z2 = z * z
    denominator = 1.0 + z2 / trials
    centre = (p_hat + z2 / (2 * trials)) / denominator
    half_width = z * math.sqrt(p_hat * (1 - p_hat) / trials + z2 / (4 * trials * trials)) / denominator
    return max(0.0, centre - half_width), min(1.0, centre + half_width)


def format_rate(successes: int, trials: int) -> str:
    """'8/10 (0.80)'."""
    return f"{successes}/{trials} ({successes / trials:.2f})" if trials else MISSING


# ---------------------------------------------------------------------------------------------
# tables (plain data, rendered to HTML and Markdown alike)


@dataclass
class Table:
    title: str
    columns: list[str]
    rows: list[list[str]]
    note: str = ""
    emphasised_last_row: bool = False


@dataclass
class Plot:
    file_name: str  # PNG next to the report
    caption: str


def _ordered_variants(episodes: pd.DataFrame) -> list[str]:
    variants = sorted(episodes["variant"].astype(str).unique(), key=str.lower)
    return (["default"] if "default" in variants else []) + [v for v in variants if v != "default"]


def _ordered_envs(episodes: pd.DataFrame) -> list[str]:
    envs = list(episodes["env"].astype(str).unique())
    return [e for e in ENV_ORDER if e in envs] + sorted(e for e in envs if e not in ENV_ORDER)


def _counts(frame: pd.DataFrame) -> tuple[int, int]:
    return int(frame["success"].astype(bool).sum()), int(len(frame))


def success_tables(episodes: pd.DataFrame) -> list[Table]:
    """Per environment: rows = tasks (+ overall), columns = variants, cells 'k/n (rate)'."""
    variants = _ordered_variants(episodes)
    tables = []
    for env in _ordered_envs(episodes):
        in_env = episodes[episodes["env"] == env]
        rows = []
        for task in sorted(in_env["task"].astype(str).unique()):
            in_task = in_env[in_env["task"] == task]
            rows.append([task] + [format_rate(*_counts(in_task[in_task["variant"] == v]))
                                  for v in variants])
        rows.append(["overall"] + [format_rate(*_counts(in_env[in_env["variant"] == v]))
                                   for v in variants])
        tables.append(Table(
            title=f"Success rate — {env} environments",
            columns=["task"] + variants,
            rows=rows,
            note="successes/trials (rate); 'overall' pools all episodes of the variant.",
            emphasised_last_row=True,
        ))
    return tables


def _horizon_of(episodes: pd.DataFrame, horizons: dict[str, str] | None) -> pd.Series:
    return episodes["task"].map(lambda t: (horizons or {}).get(t, "single"))


def summary_table(episodes: pd.DataFrame, horizons: dict[str, str] | None) -> Table:
    """Rows = variants; columns = seen and unseen single-task success, and long-horizon success."""
    horizon = _horizon_of(episodes, horizons)
    columns = [(f"{env}, single tasks", (episodes["env"] == env) & (horizon == "single"))
               for env in _ordered_envs(episodes)]
    columns.append(("long-horizon (all environments)", horizon == "long"))
    rows = [[variant] + [format_rate(*_counts(episodes[mask & (episodes["variant"] == variant)]))
                         for _, mask in columns] for variant in _ordered_variants(episodes)]
    return Table(title="Overall success: seen vs unseen, long-horizon", columns=["variant"] + [c for c, _ in columns],
                 rows=rows, note="successes/trials (rate); the paper's Table 1-3 shape, on this benchmark.")


def published_table(episodes: pd.DataFrame, horizons: dict[str, str] | None) -> Table:
    """The paper's published figures beside this benchmark's default, clearly marked as not comparable."""
    horizon = _horizon_of(episodes, horizons)
    default = episodes[episodes["variant"] == ("default" if "default" in set(episodes["variant"])
                                               else _ordered_variants(episodes)[0])]
    masks = {"overall, seen": (default["env"] == "seen") & (horizon[default.index] == "single"),
             "overall, unseen": (default["env"] == "unseen") & (horizon[default.index] == "single"),
             "long-horizon": horizon[default.index] == "long"}
    rows = [[measure, benchmark, f"{rate:.2f}", format_rate(*_counts(default[masks[measure]]))]
            for measure, benchmark, rate in PUBLISHED]
    return Table(title="Published VLMimic figures (a different benchmark) beside this one",
                 columns=["measure", "paper's benchmark", "paper (GPT-4V)", "this benchmark (default)"],
                 rows=rows, note="The paper's numbers come from RLBench and the authors' real-world tasks with "
                                 "GPT-4V; this benchmark is PyBullet with the reasoner named above. Not comparable "
                                 "one to one: shown for orientation only.")


def ablation_tables(episodes: pd.DataFrame, families: dict[str, str] | None,
                    descriptions: dict[str, str] | None = None) -> list[Table]:
    """One table per ablation family present (Table 4 of the paper): its variants and the default,
    with what each variant changes when ``descriptions`` (variant -> text) names it."""
    families, descriptions = families or {}, descriptions or {}
    tables = []
    for family in dict.fromkeys(families.get(v) for v in _ordered_variants(episodes)):
        if family in (None, "method"):
            continue
        members = ["default"] * ("default" in set(episodes["variant"])) + \
            [v for v in _ordered_variants(episodes) if families.get(v) == family]
        described = any(v in descriptions for v in members)
        rows = [[v] + [format_rate(*_counts(episodes[(episodes["variant"] == v) & (episodes["env"] == env)]))
                       for env in _ordered_envs(episodes)] + ([descriptions.get(v, "")] if described else [])
                for v in members]
        tables.append(Table(title=f"Ablation — {family}",
                            columns=["variant"] + _ordered_envs(episodes) + (["what it changes"] if described else []),
                            rows=rows, note="successes/trials (rate) over every task evaluated for the variant."))
    return tables


SWEEPS = {  # build_report keyword -> (plot file, x-axis label, caption)
    "videos_per_variant": (VIDEOS_PLOT, "demonstration videos per task",
                           "Success rate against the number of demonstration videos per task (Table 4 (c))"),
    "iterations_per_variant": ("success_vs_iterations.png", "adapter iterations",
                               "Success rate against the adapter's comparison iterations (Table 4 (e))"),
    "rounds_per_variant": ("success_vs_failure_rounds.png", "failure-reasoning rounds",
                           "Success rate against the failure-reasoning rounds (Table 4 (f))"),
}


def sweep_plot(episodes: pd.DataFrame, counts: dict[str, int], xlabel: str = "demonstration videos per task") -> bytes:
    """Success rate against a swept count (videos, iterations, rounds), one line per environment."""
    figure = Figure(figsize=(5.5, 3.4), layout="constrained")
    axis = figure.subplots()
    for env in _ordered_envs(episodes):
        points = []
        for variant, count in sorted(counts.items(), key=lambda item: item[1]):
            cell = episodes[(episodes["variant"] == variant) & (episodes["env"] == env)]
            successes, trials = _counts(cell)
            if trials:
                low, high = wilson_interval(successes, trials)
                points.append((count, successes / trials, low, high))
        if points:
            x, rate, low, high = map(np.array, zip(*points))
            axis.errorbar(x, rate, yerr=[np.maximum(rate - low, 0), np.maximum(high - rate, 0)], marker="o",
                          capsize=3, label=env)
    axis.set_xlabel(xlabel)
    axis.set_ylabel("success rate (95 % Wilson CI)")
    axis.set_ylim(0, 1.05)
    axis.grid(alpha=0.3)
    axis.legend(title="environment", frameon=False)
    return _figure_png(figure)


def _env_task_rows(episodes: pd.DataFrame) -> list[tuple[str, str, pd.DataFrame]]:
    """(env, task, episodes) in report order."""
    rows = []
    for env in _ordered_envs(episodes):
        in_env = episodes[episodes["env"] == env]
        for task in sorted(in_env["task"].unique()):
            rows.append((env, task, in_env[in_env["task"] == task]))
    return rows


def mean_by_variant_table(episodes: pd.DataFrame, column: str, title: str, fmt: str) -> Table:
    """Rows = (env,) task, columns = variants, cells = mean of ``column``."""
    variants = _ordered_variants(episodes)
    show_env = len(_ordered_envs(episodes)) > 1
    rows = []
    for env, task, frame in _env_task_rows(episodes):
        means = frame.groupby("variant")[column].mean()
        cells = [fmt.format(means[v]) if v in means.index and pd.notna(means[v]) else MISSING
                 for v in variants]
        rows.append(([env] if show_env else []) + [task] + cells)
    return Table(title=title, columns=(["env"] if show_env else []) + ["task"] + variants, rows=rows)


def effort_tables(episodes: pd.DataFrame) -> list[Table]:
    """Mean planning time and physics steps (and attempts, when any episode retried) per task."""
    tables = [
        mean_by_variant_table(episodes, "planning_time_s", "Mean planning time per episode (s)", "{:.2f}"),
        mean_by_variant_table(episodes, "steps", "Mean physics steps per episode", "{:.0f}"),
    ]
    if (episodes["attempts"] > 1).any():
        tables.append(mean_by_variant_table(episodes, "attempts", "Mean attempts per episode", "{:.2f}"))
    return tables


def failure_table(episodes: pd.DataFrame) -> Table:
    """Failed episodes counted by reason per (env,) task, summed over variants."""
    failed = episodes[~episodes["success"].astype(bool)].copy()
    failed["failure_reason"] = failed["failure_reason"].fillna("").astype(str).replace("", "unspecified")
    if failed.empty:
        return Table(title="Failure reasons", columns=[], rows=[], note="No failed episodes.")
    reasons = failed["failure_reason"].value_counts().index.tolist()  # most frequent first
    show_env = len(_ordered_envs(episodes)) > 1
    rows = []
    for env, task, frame in _env_task_rows(episodes):
        counts = frame.loc[~frame["success"].astype(bool), "failure_reason"].fillna("").astype(str) \
            .replace("", "unspecified").value_counts()
        cells = [str(int(counts.get(reason, 0))) if counts.get(reason, 0) else "" for reason in reasons]
        rows.append(([env] if show_env else []) + [task] + cells
                    + [f"{int(counts.sum())}/{len(frame)}"])
    return Table(
        title="Failure reasons",
        columns=(["env"] if show_env else []) + ["task"] + reasons + ["failed/trials"],
        rows=rows,
        note="Failed episodes per reason, summed over all variants; per-variant detail is in the "
             "episode table logged with each MLflow run.",
    )


# ---------------------------------------------------------------------------------------------
# plots


def _figure_png(figure: Figure) -> bytes:
    FigureCanvasAgg(figure)
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=110, bbox_inches="tight")
    return buffer.getvalue()


def success_plot(episodes: pd.DataFrame) -> bytes:
    """Grouped bars of success rate per task and variant, with 95 % Wilson intervals."""
    envs = _ordered_envs(episodes)
    variants = _ordered_variants(episodes)
    tasks_per_env = [sorted(episodes.loc[episodes["env"] == env, "task"].astype(str).unique())
                     for env in envs]
    widest = max(len(t) for t in tasks_per_env)
    # Environments stacked vertically so the picture fits a page width with many tasks.
    width = min(14.0, max(5.0, 0.32 * widest * max(1, len(variants)) + 2.0))
    figure = Figure(figsize=(width, 3.3 * len(envs) + 0.6), layout="constrained")
    axes = figure.subplots(len(envs), 1, sharey=True, squeeze=False)[:, 0]
    colours = [f"C{i % 10}" for i in range(len(variants))]
    bar_width = 0.8 / max(1, len(variants))
    for axis, env, tasks in zip(axes, envs, tasks_per_env):
        positions = np.arange(len(tasks))
        for index, variant in enumerate(variants):
            rates, lower, upper, labels = [], [], [], []
            for task in tasks:
                cell = episodes[(episodes["env"] == env) & (episodes["task"] == task)
                                & (episodes["variant"] == variant)]
                successes, trials = _counts(cell)
                low, high = wilson_interval(successes, trials)
                rate = successes / trials if trials else np.nan
                rates.append(rate)
                labels.append(f"{successes}/{trials}" if trials else "")
                # max(0, ...): at 0/n or n/n the interval's end equals the rate up to rounding
                lower.append(max(0.0, rate - low) if trials else 0.0)
                upper.append(max(0.0, high - rate) if trials else 0.0)
            offsets = positions - 0.4 + bar_width * (index + 0.5)
            axis.bar(offsets, rates, bar_width * 0.92, color=colours[index],
                     label=variant if axis is axes[0] else None,
                     yerr=[lower, upper], capsize=3, error_kw={"elinewidth": 1, "ecolor": "0.25"})
            for x, rate, label in zip(offsets, rates, labels):
                # k/n at the foot of each bar: shows the trial count, and 0/n bars would be invisible
                filled = not np.isnan(rate) and rate > 0.18
                axis.text(x, 0.015, label, rotation=90, ha="center", va="bottom", fontsize=7,
                          color="white" if filled else "0.2",
                          bbox=None if filled else {"facecolor": "white", "edgecolor": "none", "pad": 0.6})
        axis.set_xticks(positions, tasks, rotation=25 if widest > 3 else 0,
                        ha="right" if widest > 3 else "center")
        axis.set_ylim(0, 1.05)
        axis.set_title(f"{env} environments")
        axis.set_ylabel("success rate (95 % Wilson CI)")
        axis.grid(axis="y", alpha=0.3)
        axis.set_axisbelow(True)
    if len(variants) > 1:
        figure.legend(title="variant", loc="outside right upper", frameon=False)
    return _figure_png(figure)


def planning_time_plot(episodes: pd.DataFrame) -> bytes:
    """Box plot of planning time per task (all envs and variants), episodes drawn as dots."""
    tasks = sorted(episodes["task"].astype(str).unique())
    samples = [episodes.loc[episodes["task"] == t, "planning_time_s"].astype(float).dropna().to_numpy()
               for t in tasks]
    figure = Figure(figsize=(max(4.5, 0.8 * len(tasks) + 1.5), 4.0), layout="constrained")
    axis = figure.subplots()
    positions = np.arange(1, len(tasks) + 1)
    axis.boxplot([s if len(s) else [np.nan] for s in samples], positions=positions, widths=0.5,
                 showfliers=False, medianprops={"color": "C1"})
    jitter = np.random.default_rng(0)  # fixed, so the same table draws the same picture
    for position, sample in zip(positions, samples):
        axis.scatter(position + jitter.uniform(-0.12, 0.12, len(sample)), sample, s=10,
                     color="C0", alpha=0.6, zorder=3)
    values = np.concatenate([s for s in samples if len(s)]) if any(len(s) for s in samples) else np.array([])
    positive = values[values > 0]
    if len(positive) and positive.max() / positive.min() > 50:
        axis.set_yscale("log")  # one slow task would otherwise flatten all the others
        axis.set_title("Planning time per task (log scale)")
    axis.set_xticks(positions, tasks, rotation=25 if len(tasks) > 3 else 0,
                    ha="right" if len(tasks) > 3 else "center")
    axis.set_ylabel("planning time per episode (s)")
    if axis.get_yscale() != "log":
        axis.set_title("Planning time per task")
    axis.grid(axis="y", alpha=0.3)
    axis.set_axisbelow(True)
    return _figure_png(figure)


# ---------------------------------------------------------------------------------------------
# grounding errors and stage timings


GROUNDING_PLOT, TIMING_PLOT = "grounding_errors.png", "stage_timings.png"
NOT_AVAILABLE = "not available"
# the method's stages as the asset groups name them, in pipeline order
STAGES = ("keyframes", "task_recognition", "segmentation", "interaction_extraction", "constraint_learning",
          "bank_indexing", "adaptation", "sim_evaluation")


def grounding_error_table(samples: pd.DataFrame | None, without_truth: Sequence[str] = (),
                          measures: dict[str, tuple[str, str]] | None = None) -> Table:
    """Per measure: videos, samples, median, 90th percentile and maximum of the grounding errors
    (``samples``: video, measure, value, as `evaluation.grounding_errors` computes them)."""
    title = "Grounding accuracy against the videos' ground truth"
    if samples is None:
        return Table(title, [], [], note=f"{NOT_AVAILABLE}: no grounded videos were given to the report.")
    if samples.empty:
        reason = (f"none of the {len(without_truth)} ingested video(s) carries ground truth" if without_truth
                  else "no ingested video was grounded")
        return Table(title, [], [], note=f"{NOT_AVAILABLE}: {reason}.")
    measures = measures or {}
    rows = []
    for measure in dict.fromkeys(samples["measure"]):
        found = samples[samples["measure"] == measure]
        values = found["value"].astype(float).to_numpy()
        unit = measures.get(measure, ("", ""))[0]
        rows.append([measure, unit, str(found["video"].nunique()), str(len(values)), f"{np.median(values):.2f}",
                     f"{np.percentile(values, 90):.2f}", f"{values.max():.2f}"])
    videos = samples["video"].nunique()
    note = (f"Errors of the grounded artifacts of {videos} ingested video(s) against their ground_truth "
            "metadata (evaluation only reads it); object errors after each track's fixed offset at its first "
            "frame; the gripper against the recorded /hand/pose (0 when that pose was used: privileged).")
    if without_truth:
        note += f" {len(without_truth)} video(s) without ground truth are not counted."
    return Table(title, ["measure", "unit", "videos", "samples", "median", "p90", "max"], rows, note=note)


def grounding_error_plot(samples: pd.DataFrame, measures: dict[str, tuple[str, str]] | None = None) -> bytes:
    """One panel per measure: a histogram of the samples with the median marked."""
    measures = measures or {}
    names = list(dict.fromkeys(samples["measure"]))
    columns = min(3, len(names))
    rows = math.ceil(len(names) / columns)
    figure = Figure(figsize=(4.0 * columns, 2.9 * rows), layout="constrained")
    axes = np.atleast_1d(figure.subplots(rows, columns, squeeze=False).ravel())
    for axis, name in zip(axes, names):
        values = samples.loc[samples["measure"] == name, "value"].astype(float).to_numpy()
        unit = measures.get(name, ("", ""))[0]
        axis.set_title(f"{name} ({len(values)} samples)", fontsize=10)
        axis.set_xlabel(f"error ({unit})" if unit else "error")
        if np.ptp(values) == 0:        # e.g. the recorded hand pose used as the track: a histogram of one bar
            axis.text(0.5, 0.5, f"every sample {values[0]:g}", ha="center", va="center", transform=axis.transAxes)
            axis.set_xticks([])
            axis.set_yticks([])
            continue
        discrete = unit == "frames"
        bins = np.arange(-0.5, values.max() + 1.5) if discrete and values.max() < 60 else 30
        axis.hist(values, bins=bins, color="C0", alpha=0.8, edgecolor="white")
        axis.axvline(float(np.median(values)), color="C1", label=f"median {np.median(values):.2f}")
        axis.set_ylabel("count")
        axis.legend(frameon=False, fontsize=8)
        axis.grid(alpha=0.3)
    for axis in axes[len(names):]:
        axis.set_visible(False)
    return _figure_png(figure)


def _stage_order(timings: pd.DataFrame) -> list[str]:
    present = list(dict.fromkeys(timings["stage"].astype(str)))
    return [s for s in STAGES if s in present] + [s for s in present if s not in STAGES]


def stage_timing_table(timings: pd.DataFrame | None) -> Table:
    """Per stage: materialisations, total, mean and longest step seconds (``timings``: stage, asset,
    partition, seconds; one row per materialised asset partition behind the report)."""
    title = "Seconds per stage"
    if timings is None or timings.empty:
        return Table(title, [], [], note=f"{NOT_AVAILABLE}: no step timings of the runs behind the report.")
    rows = []
    for stage in _stage_order(timings):
        seconds = timings.loc[timings["stage"] == stage, "seconds"].astype(float)
        rows.append([stage, str(len(seconds)), f"{seconds.sum():.1f}", f"{seconds.mean():.2f}", f"{seconds.max():.2f}"])
    total = timings["seconds"].astype(float)
    rows.append(["all stages", str(len(total)), f"{total.sum():.1f}", f"{total.mean():.2f}", f"{total.max():.2f}"])
    return Table(title, ["stage", "materialisations", "total s", "mean s", "max s"], rows, emphasised_last_row=True,
                 note="Step durations of the latest materialisation of every asset partition behind this report "
                      "(Dagster step statistics); a stage is the asset group of the method's stage.")


def stage_timing_plot(timings: pd.DataFrame) -> bytes:
    """Horizontal bars of total seconds per stage; each materialisation's seconds drawn as a dot."""
    stages = _stage_order(timings)
    figure = Figure(figsize=(7.0, 0.45 * len(stages) + 1.4), layout="constrained")
    axis = figure.subplots()
    positions = np.arange(len(stages))[::-1]
    totals = [float(timings.loc[timings["stage"] == s, "seconds"].sum()) for s in stages]
    axis.barh(positions, totals, color="C0", alpha=0.35, label="total")
    for position, stage in zip(positions, stages):
        seconds = timings.loc[timings["stage"] == stage, "seconds"].astype(float).to_numpy()
        axis.scatter(seconds, np.full(len(seconds), position), s=12, color="C0", zorder=3,
                     label="one materialisation" if position == positions[0] else None)
    for position, total in zip(positions, totals):
        axis.text(total, position + 0.3, f" {total:.1f} s", va="center", fontsize=8)
    axis.set_yticks(positions, stages)
    axis.set_xlabel("seconds")
    axis.set_title("Seconds per stage (total, and per asset partition)")
    axis.grid(axis="x", alpha=0.3)
    axis.set_axisbelow(True)
    figure.legend(frameon=False, fontsize=8, loc="outside lower center", ncols=2)
    axis.set_xlim(0, max(totals + [1e-3]) * 1.18)
    return _figure_png(figure)


# ---------------------------------------------------------------------------------------------
# header facts


def _compress_integers(values: Iterable[int]) -> str:
    """[0, 1, 2, 5, 7, 8] -> '0–2, 5, 7–8'."""
    numbers = sorted(set(int(v) for v in values))
    parts, start = [], None
    for index, number in enumerate(numbers):
        if start is None:
            start = number
        if index + 1 == len(numbers) or numbers[index + 1] != number + 1:
            parts.append(str(start) if start == number else f"{start}–{number}")
            start = None
    return ", ".join(parts)


def _as_text(value: Any) -> str:
    if isinstance(value, dict):
        return ", ".join(f"{k}: {v}" for k, v in value.items())
    if isinstance(value, (list, tuple, set)):
        items = list(value)
        if items and all(isinstance(v, (int, np.integer)) for v in items):
            return _compress_integers(items)
        return ", ".join(str(v) for v in items)
    return str(value)


def header_facts(episodes: pd.DataFrame, context: dict | None) -> list[tuple[str, str]]:
    """(label, text) pairs for the header: reasoner, perception, videos, ids, seeds, extras."""
    context = dict(context or {})
    facts: list[tuple[str, str]] = []
    reasoners = context.pop("reasoner", None) or sorted(episodes["reasoner"].astype(str).unique())
    reasoners = [reasoners] if isinstance(reasoners, str) else list(reasoners)
    facts.append(("Reasoner", "; ".join(REASONER_NOTES.get(r, r) for r in reasoners) or MISSING))
    perceptions = context.pop("perception", None) or sorted(episodes["perception"].astype(str).unique())
    perceptions = [perceptions] if isinstance(perceptions, str) else list(perceptions)
    facts.append(("Perception", "; ".join(PERCEPTION_NOTES.get(p, p) for p in perceptions) or MISSING))
    labels = {
        "videos_per_task": "Demonstration videos per task",
        "dagster_run_id": "Dagster run id",
        "mlflow_run_ids": "MLflow run ids",
        "seeds": "Evaluation seeds",
    }
    if "seeds" not in context and len(episodes):
        context["seeds"] = episodes["seed"].astype(int).tolist()
    for key, label in labels.items():
        if key in context:
            facts.append((label, _as_text(context.pop(key))))
    for key, value in context.items():  # anything else the caller wants on record
        facts.append((str(key).replace("_", " ").capitalize(), _as_text(value)))
    facts.append(("Episodes", str(len(episodes))))
    return facts


# ---------------------------------------------------------------------------------------------
# rendering


_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; max-width: 72rem;
       margin: 2rem auto; padding: 0 1rem; color: #1b1b1b; line-height: 1.45; }
h1 { font-size: 1.6rem; } h2 { font-size: 1.2rem; margin-top: 2rem; }
table { border-collapse: collapse; margin: 0.5rem 0 0.3rem; font-size: 0.92rem; }
th, td { border: 1px solid #c8c8c8; padding: 0.25rem 0.6rem; text-align: left; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
th { background: #f0f0f0; }
tr.total td { font-weight: 600; background: #fafafa; }
dl { display: grid; grid-template-columns: max-content auto; gap: 0.2rem 1rem; }
dt { font-weight: 600; } dd { margin: 0; }
p.note { color: #555; font-size: 0.85rem; margin-top: 0; }
img { max-width: 100%; height: auto; border: 1px solid #e0e0e0; }
figure { margin: 1rem 0; } figcaption { color: #555; font-size: 0.85rem; }
"""


def _is_numeric_cell(text: str) -> bool:
    return bool(text) and (text[0].isdigit() or text == MISSING)


def _html_table(table: Table) -> str:
    head = "".join(f"<th>{html.escape(c)}</th>" for c in table.columns)
    body = []
    for index, row in enumerate(table.rows):
        total = table.emphasised_last_row and index == len(table.rows) - 1
        cells = "".join(
            f'<td class="num">{html.escape(c)}</td>' if column > 0 and _is_numeric_cell(c)
            else f"<td>{html.escape(c)}</td>"
            for column, c in enumerate(row))
        body.append(f'<tr class="total">{cells}</tr>' if total else f"<tr>{cells}</tr>")
    parts = [f"<h2>{html.escape(table.title)}</h2>"]
    if table.rows:
        parts.append(f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>")
    if table.note:
        parts.append(f'<p class="note">{html.escape(table.note)}</p>')
    return "\n".join(parts)


def _html_plot(plot: Plot) -> str:
    return (f'<figure><img src="{html.escape(plot.file_name, quote=True)}" '
            f'alt="{html.escape(plot.caption, quote=True)}">'
            f"<figcaption>{html.escape(plot.caption)}</figcaption></figure>")


def render_html(title: str, facts: Sequence[tuple[str, str]], sections: Sequence[Table | Plot],
                generated: str) -> str:
    """The whole report page; plots are PNG files next to the page."""
    fact_items = "\n".join(f"<dt>{html.escape(k)}</dt><dd>{html.escape(v)}</dd>" for k, v in facts)
    body = "\n".join(_html_plot(x) if isinstance(x, Plot) else _html_table(x) for x in sections)
    return (
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
        f"<title>{html.escape(title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
        f"<h1>{html.escape(title)}</h1>\n<p class=\"note\">Generated {html.escape(generated)}</p>\n"
        f"<dl>\n{fact_items}\n</dl>\n{body}\n</body>\n</html>\n"
    )


def _markdown_cell(text: str) -> str:
    """Text safe inside a Markdown table cell: no raw HTML, no column breaks."""
    text = html.escape(text, quote=False)  # Markdown passes raw HTML through
    return text.replace("\\", "\\\\").replace("|", "\\|").replace("\n", " ")


def _markdown_table(table: Table) -> str:
    lines = [f"## {_markdown_cell(table.title)}", ""]
    if table.rows:
        lines.append("| " + " | ".join(_markdown_cell(c) for c in table.columns) + " |")
        lines.append("| " + " | ".join("---" if i == 0 else "---:" for i in range(len(table.columns))) + " |")
        for index, row in enumerate(table.rows):
            cells = [_markdown_cell(c) for c in row]
            if table.emphasised_last_row and index == len(table.rows) - 1:
                cells = [f"**{c}**" if c else c for c in cells]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    if table.note:
        lines += [f"_{_markdown_cell(table.note)}_", ""]
    return "\n".join(lines)


def render_markdown(title: str, facts: Sequence[tuple[str, str]], sections: Sequence[Table | Plot],
                    generated: str) -> str:
    """The same content as ``render_html`` in Markdown."""
    lines = [f"# {_markdown_cell(title)}", "", f"_Generated {generated}_", ""]
    lines += [f"- **{_markdown_cell(key)}:** {_markdown_cell(value)}" for key, value in facts] + [""]
    for section in sections:
        if isinstance(section, Plot):
            lines += [f"![{_markdown_cell(section.caption)}]({section.file_name})", ""]
        else:
            lines.append(_markdown_table(section))
    return "\n".join(lines).rstrip() + "\n"


# ---------------------------------------------------------------------------------------------
# entry point


def build_report(
    episodes: pd.DataFrame,
    out_dir: Path,
    *,
    title: str = DEFAULT_TITLE,
    context: dict | None = None,
    horizons: dict[str, str] | None = None,
    families: dict[str, str] | None = None,
    videos_per_variant: dict[str, int] | None = None,
    iterations_per_variant: dict[str, int] | None = None,
    rounds_per_variant: dict[str, int] | None = None,
    descriptions: dict[str, str] | None = None,
    grounding_samples: pd.DataFrame | None = None,
    videos_without_truth: Sequence[str] = (),
    grounding_measures: dict[str, tuple[str, str]] | None = None,
    stage_timings: pd.DataFrame | None = None,
    bench_results: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Write index.html, report.md and the PNG plots into ``out_dir``.

    ``horizons`` (task -> "single"/"long"), ``families`` (variant -> ablation family),
    ``descriptions`` (variant -> what it changes) and ``videos_per_variant`` /
    ``iterations_per_variant`` / ``rounds_per_variant`` (variant -> the swept count, for the
    success-vs-count plots) add the overall, published-figures and ablation tables and the sweep plots.
    ``grounding_samples`` (video, measure, value; see `evaluation.grounding_errors`, whose MEASURES
    are ``grounding_measures``) and ``stage_timings`` (stage, asset, partition, seconds) add the
    grounding-error and per-stage sections; without them those sections say "not available".
    ``bench_results`` (bench/results.json, parsed) adds the performance table and stage-rate plot.

    Returns ``{"html": Path, "markdown": Path, "plots": [Path, ...]}``.
    """
    missing = [c for c in EPISODE_COLUMNS if c not in episodes.columns]
    if missing:
        raise ValueError(f"episode table lacks columns: {', '.join(missing)}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    episodes = episodes.copy()
    for column in ("task", "env", "variant"):
        episodes[column] = episodes[column].astype(str)

    facts = header_facts(episodes, context)
    sections: list[Table | Plot] = []
    if len(episodes):
        success_figure = Plot(SUCCESS_PLOT, "Success rate per task and variant; error bars are 95 % "
                                            "Wilson intervals (wide when trials are few).")
        planning_figure = Plot(PLANNING_PLOT, "Planning time per episode, by task "
                                              "(all environments and variants).")
        atomic_write_bytes(out_dir / success_figure.file_name, success_plot(episodes))
        atomic_write_bytes(out_dir / planning_figure.file_name, planning_time_plot(episodes))
        planning_table, *other_effort = effort_tables(episodes)
        ablations: list[Table | Plot] = list(ablation_tables(episodes, families, descriptions))
        sweeps = {"videos_per_variant": videos_per_variant, "iterations_per_variant": iterations_per_variant,
                  "rounds_per_variant": rounds_per_variant}
        for keyword, (file_name, xlabel, caption) in SWEEPS.items():
            counts = {v: n for v, n in (sweeps[keyword] or {}).items() if v in set(episodes["variant"])}
            if len(counts) >= 2:
                figure = Plot(file_name, f"{caption}; error bars are 95 % Wilson intervals.")
                atomic_write_bytes(out_dir / figure.file_name, sweep_plot(episodes, counts, xlabel))
                ablations.append(figure)
        sections = [summary_table(episodes, horizons), published_table(episodes, horizons),
                    *success_tables(episodes), success_figure, *ablations, planning_table, planning_figure,
                    *other_effort, failure_table(episodes)]
    else:
        sections = [Table(title="Results", columns=[], rows=[], note="No episodes were evaluated.")]
    sections.append(grounding_error_table(grounding_samples, videos_without_truth, grounding_measures))
    if grounding_samples is not None and not grounding_samples.empty:
        figure = Plot(GROUNDING_PLOT, "Grounding errors of the ingested videos against their ground truth; "
                                      "the orange line is the median.")
        atomic_write_bytes(out_dir / figure.file_name, grounding_error_plot(grounding_samples, grounding_measures))
        sections.append(figure)
    sections.append(stage_timing_table(stage_timings))
    if stage_timings is not None and not stage_timings.empty:
        figure = Plot(TIMING_PLOT, "Seconds per stage of the runs behind this report: bars are totals, dots "
                                   "single asset partitions.")
        atomic_write_bytes(out_dir / figure.file_name, stage_timing_plot(stage_timings))
        sections.append(figure)
    if bench_results is not None:
        # imported here: the performance section builds on this module's tables and figures
        from vlmimic_pipeline.evaluation.benchmarks import STAGE_PLOT, benchmark_table, stage_rate_plot, stage_rates

        sections.append(benchmark_table(bench_results))
        rates = stage_rates(bench_results)
        if rates:
            figure = Plot(STAGE_PLOT, "Frames per second of each grounding stage on one 150-frame 320x240 demo "
                                      "(bench/grounding.py); the dashed line is decoding the video alone.")
            decode = bench_results.get("grounding", {}).get("decode_frames_per_s")
            atomic_write_bytes(out_dir / figure.file_name, stage_rate_plot(rates, decode))
            sections.append(figure)

    generated = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    html_path, markdown_path = out_dir / HTML_NAME, out_dir / MARKDOWN_NAME
    # Plots and Markdown first: the HTML is what a user opens, so it appears last and complete.
    atomic_write_bytes(markdown_path, render_markdown(title, facts, sections, generated).encode())
    atomic_write_bytes(html_path, render_html(title, facts, sections, generated).encode())
    plots = [out_dir / section.file_name for section in sections if isinstance(section, Plot)]
    return {"html": html_path, "markdown": markdown_path, "plots": plots}
