"""The evaluation report: tables with the right k/n figures, valid plots, Wilson intervals."""

import html
import struct

import pandas as pd
import pytest

from vlmimic_pipeline.evaluation.report import build_report, format_rate, wilson_interval

# (task, env, variant) -> outcomes; every k/n below is distinct so a mix-up shows.
OUTCOMES = {
    ("open_drawer", "seen", "default"): [True] * 8 + [False] * 2,
    ("open_drawer", "seen", "no_comparison"): [True] * 5 + [False] * 5,
    ("pick_cube", "seen", "default"): [True] * 3 + [False] * 1,
    ("pick_cube", "seen", "no_comparison"): [False] * 3,
    ("open_drawer", "unseen", "default"): [True] * 6 + [False] * 4,
    ("pick_cube", "unseen", "default"): [True] * 1 + [False] * 6,
}
FAILURE_REASONS = ["grasp_slipped", "ik_unreachable"]


def make_episodes() -> pd.DataFrame:
    rows = []
    for (task, env, variant), outcomes in OUTCOMES.items():
        for seed, success in enumerate(outcomes):
            rows.append({
                "task": task, "env": env, "variant": variant, "seed": seed, "success": success,
                "failure_reason": "" if success else FAILURE_REASONS[seed % 2],
                "planning_time_s": 0.2 + 0.1 * seed, "steps": 1000 + 10 * seed, "attempts": 1 + seed % 2,
                "reasoner": "geometric", "perception": "privileged",
            })
    return pd.DataFrame(rows)


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out_dir = tmp_path_factory.mktemp("report")
    context = {"videos_per_task": {"open_drawer": 3, "pick_cube": 2}, "dagster_run_id": "run<&>42",
               "mlflow_run_ids": {"open_drawer/seen/default": "abc123"}}
    paths = build_report(make_episodes(), out_dir, context=context)
    return paths, paths["html"].read_text(), paths["markdown"].read_text()


@pytest.mark.parametrize("successes, trials, low, high", [
    (8, 10, 0.4902, 0.9433),   # textbook values
    (0, 10, 0.0, 0.2775),
    (10, 10, 0.7225, 1.0),
    (1, 2, 0.0945, 0.9055),
])
def test_wilson_interval(successes, trials, low, high):
    assert wilson_interval(successes, trials) == pytest.approx((low, high), abs=1e-4)


def test_wilson_interval_without_trials_is_uninformative():
    assert wilson_interval(0, 0) == (0.0, 1.0)


def test_format_rate():
    assert format_rate(8, 10) == "8/10 (0.80)"


@pytest.mark.parametrize("key", list(OUTCOMES))
def test_html_and_markdown_carry_each_k_over_n(report, key):
    _, html_text, markdown_text = report
    outcomes = OUTCOMES[key]
    figure = format_rate(sum(outcomes), len(outcomes))
    assert figure in html_text and figure in markdown_text
    assert key[0] in html_text


@pytest.mark.parametrize("env, figure", [("seen", "11/14 (0.79)"), ("seen", "5/13 (0.38)"),
                                         ("unseen", "7/17 (0.41)")])
def test_overall_rows_pool_episodes(report, env, figure):
    _, html_text, _ = report
    section = html_text.split(f"Success rate — {env} environments")[1].split("<h2>")[0]
    assert "overall" in section and figure in section


def test_seen_and_unseen_tables_are_separate(report):
    _, html_text, _ = report
    unseen_section = html_text.split("Success rate — unseen environments")[1].split("<h2>")[0]
    assert "8/10 (0.80)" not in unseen_section  # a seen-only figure


@pytest.mark.parametrize("reason", FAILURE_REASONS)
def test_failure_reasons_listed(report, reason):
    assert reason in report[1] and reason in report[2]


def test_context_in_header_and_escaped(report):
    _, html_text, markdown_text = report
    assert html.escape("run<&>42") in html_text and "run<&>42" not in html_text
    assert "run<&>42" not in markdown_text  # Markdown renders raw HTML too
    assert "abc123" in html_text and "abc123" in markdown_text
    assert "not a VLM" in html_text and "privileged" in html_text
    assert "open_drawer: 3" in html_text


def png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def test_plots_are_valid_pngs_referenced_by_both_documents(report):
    paths, html_text, markdown_text = report
    assert len(paths["plots"]) == 2
    for plot in paths["plots"]:
        data = plot.read_bytes()
        width, height = png_size(data)
        assert width >= 300 and height >= 200 and len(data) > 10_000
        assert f'<img src="{plot.name}"' in html_text and f"]({plot.name})" in markdown_text
        assert plot.parent == paths["html"].parent


def test_empty_episode_table_still_reports(tmp_path):
    paths = build_report(make_episodes().iloc[0:0], tmp_path)
    assert paths["plots"] == [] and "No episodes" in paths["html"].read_text()


def test_missing_columns_are_refused(tmp_path):
    with pytest.raises(ValueError, match="failure_reason"):
        build_report(make_episodes().drop(columns="failure_reason"), tmp_path)


GROUNDING_SAMPLES = pd.DataFrame(
    [("a", "segment boundary", v) for v in (0, 1, 1, 2)] + [("b", "segment boundary", 7)]
    + [("a", "object translation", v) for v in (0.2, 0.4, 0.9)], columns=["video", "measure", "value"])
# a stage's rows in pipeline order would hide a sort by name: constraint_learning before keyframes
STAGE_TIMINGS = pd.DataFrame([("constraint_learning", "grasp_constraints", "v1", 0.5),
                              ("keyframes", "keyframes", "v1", 1.25), ("keyframes", "raw_video", "v1", 0.25),
                              ("sim_evaluation", "sim_evaluation", "stack@seen|default", 12.0)],
                             columns=["stage", "asset", "partition", "seconds"])


@pytest.fixture(scope="module")
def ablation_report(tmp_path_factory):
    rows = []
    outcomes = {("stack", "seen", "default"): [True] * 3 + [False], ("stack", "seen", "videos_1"): [True] + [False] * 3,
                ("stack", "seen", "videos_3"): [True] * 2 + [False] * 2, ("tidy", "seen", "default"): [True, False],
                ("stack", "unseen", "default"): [True, False, False], ("stack", "seen", "grouping_dbscan"): [False],
                ("stack", "seen", "comparison_visual"): [True, True, False], ("stack", "seen", "comparison_keypoint"): [True]}
    for (task, env, variant), results in outcomes.items():
        for seed, success in enumerate(results):
            rows.append({"task": task, "env": env, "variant": variant, "seed": seed, "success": success,
                         "failure_reason": "" if success else "slip", "planning_time_s": 0.1, "steps": 1,
                         "attempts": 1, "reasoner": "geometric", "perception": "privileged"})
    out = tmp_path_factory.mktemp("ablations")
    paths = build_report(pd.DataFrame(rows), out, horizons={"stack": "single", "tidy": "long"},
                         families={"default": "method", "videos_1": "videos", "videos_3": "videos",
                                   "grouping_dbscan": "grasp grouping", "comparison_visual": "comparison",
                                   "comparison_keypoint": "comparison"},
                         descriptions={"comparison_visual": "the two rendered views only"},
                         videos_per_variant={"videos_1": 1, "videos_3": 3},
                         grounding_samples=GROUNDING_SAMPLES, videos_without_truth=["ros-bag"],
                         grounding_measures={"segment boundary": ("frames", ""), "object translation": ("cm", "")},
                         stage_timings=STAGE_TIMINGS)
    return paths, paths["markdown"].read_text()


def test_index_html_is_the_entry(ablation_report):
    assert ablation_report[0]["html"].name == "index.html"


def test_overall_table_separates_seen_unseen_and_long_horizon(ablation_report):
    markdown = ablation_report[1]
    row = next(line for line in markdown.splitlines() if line.startswith("| default |"))
    assert "3/4" in row and "1/3" in row and "1/2" in row       # seen single, unseen single, long-horizon


def test_published_figures_are_beside_ours_and_marked_as_another_benchmark(ablation_report):
    markdown = ablation_report[1]
    assert "a different benchmark" in markdown and "RLBench" in markdown and "0.76" in markdown
    assert "Not comparable" in markdown


@pytest.mark.parametrize("family, variant, cell", [("videos", "videos_1", "1/4"), ("videos", "videos_3", "2/4"),
                                                   ("grasp grouping", "grouping_dbscan", "0/1")])
def test_ablation_tables_per_family(ablation_report, family, variant, cell):
    section = ablation_report[1].split(f"Ablation — {family}")[1].split("##")[0]
    assert f"| {variant} | {cell}" in section and "| default |" in section


def test_success_vs_videos_plot_is_a_png(ablation_report):
    plots = {p.name: p for p in ablation_report[0]["plots"]}
    assert plots["success_vs_videos.png"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("variant, cell, described", [("comparison_visual", "2/3", "the two rendered views only"),
                                                      ("comparison_keypoint", "1/1", "")])
def test_comparison_family_has_its_ablation_table_with_what_each_changes(ablation_report, variant, cell, described):
    section = ablation_report[1].split("Ablation — comparison")[1].split("##")[0]
    row = next(line for line in section.splitlines() if line.startswith(f"| {variant} |"))
    assert cell in row and row.rstrip(" |").endswith(described) and "what it changes" in section


def test_grounding_errors_table_gives_each_measure_over_its_samples(ablation_report):
    section = ablation_report[1].split("Grounding accuracy")[1].split("##")[0]
    # measure | unit | videos | samples | median | p90 | max
    assert "| segment boundary | frames | 2 | 5 | 1.00 | 5.00 | 7.00 |" in section
    assert "| object translation | cm | 1 | 3 | 0.40 | 0.80 | 0.90 |" in section
    assert "1 video(s) without ground truth" in section


def test_stage_timings_table_sums_per_stage_in_pipeline_order(ablation_report):
    section = ablation_report[1].split("Seconds per stage")[1].split("##")[0]
    stages = [line.split("|")[1].strip() for line in section.splitlines() if line.startswith("| ")][2:]
    assert stages == ["keyframes", "constraint_learning", "sim_evaluation", "**all stages**"]
    assert "| keyframes | 2 | 1.5 | 0.75 | 1.25 |" in section and "| **14.0** |" in section


@pytest.mark.parametrize("name", ["grounding_errors.png", "stage_timings.png"])
def test_grounding_and_timing_plots_are_pngs_in_both_documents(ablation_report, name):
    plots = {p.name: p for p in ablation_report[0]["plots"]}
    width, height = png_size(plots[name].read_bytes())
    assert width >= 300 and height >= 200 and f"]({name})" in ablation_report[1]


@pytest.mark.parametrize("samples, without, reason", [
    (None, [], "no grounded videos were given"),
    (GROUNDING_SAMPLES.iloc[0:0], ["ros-1", "folder-2"], "none of the 2 ingested video(s) carries ground truth")])
def test_without_ground_truth_the_grounding_section_says_not_available(tmp_path, samples, without, reason):
    paths = build_report(make_episodes(), tmp_path, grounding_samples=samples, videos_without_truth=without)
    markdown = paths["markdown"].read_text()
    assert f"not available: {reason}" in markdown and "grounding_errors.png" not in markdown
    assert "Seconds per stage" in markdown and "not available: no step timings" in markdown
