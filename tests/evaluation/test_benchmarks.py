import json

import pytest

from vlmimic_pipeline.evaluation.benchmarks import (
    benchmark_table, load_bench_results, stage_rate_plot, stage_rates)

RESULTS = {
    "measured_at": "2026-12-12T20:00:00+00:00", "machine": {"cpus": 2, "load_avg_1m": 0.5},
    "io_decode": {"frames_vs_floor_throughput": 0.78},
    "parallel": {"grounding": {"speedup": 1.84}, "episodes": {"speedup": 1.2}},
    "grounding": {"decode_frames_per_s": 900.0,
                  "pixels": {"end_to_end_s": 7.5, "stages": {"keyframes": {"frames_per_s": 800.0},
                                                             "observe": {"frames_per_s": 30.0}}},
                  "privileged": {"stages": {"keyframes": {"frames_per_s": 850.0}}},
                  "gripper_icp": {"end_to_end_s": 12.0}},
}


def _row(table, measure):
    return next(row for row in table.rows if row[0].startswith(measure))


@pytest.mark.parametrize("measure, value, met", [
    ("MCAP frames()", "78%", "yes"),
    ("2 workers vs 1, per-video", "1.84x", "yes"),
    ("2 workers vs 1, evaluation", "1.20x", "no"),
    ("grounding 150 frames 320x240, pixel-only", "12.00", "no"),
    ("grounding 150 frames, pixels segmenter", "7.50", "—"),
])
def test_rows_carry_value_and_whether_the_target_is_met(measure, value, met):
    row = _row(benchmark_table(RESULTS), measure)
    assert (row[1], row[3]) == (value, met)


def test_figures_not_measured_are_left_out():
    table = benchmark_table(RESULTS)
    assert not any(row[0].startswith("OMPL") for row in table.rows)
    assert benchmark_table({}).rows == [] and "No benchmark figures" in benchmark_table({}).note


def test_results_file_missing_or_corrupt(tmp_path):
    assert load_bench_results(tmp_path / "absent.json") == {}
    (tmp_path / "results.json").write_text(json.dumps(RESULTS))
    assert load_bench_results(tmp_path / "results.json")["io_decode"]["frames_vs_floor_throughput"] == 0.78
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ValueError, match="bad.json"):
        load_bench_results(tmp_path / "bad.json")


def test_stage_plot_is_a_png():
    rates = stage_rates(RESULTS)
    assert rates == {"pixels": {"keyframes": 800.0, "observe": 30.0}, "privileged": {"keyframes": 850.0}}
    assert stage_rate_plot(rates, 900.0).startswith(b"\x89PNG\r\n\x1a\n")


def test_report_carries_the_performance_section(tmp_path):
    from tests.evaluation.test_report import make_episodes
    from vlmimic_pipeline.evaluation.report import build_report

    paths = build_report(make_episodes(), tmp_path, bench_results=RESULTS)
    page = paths["html"].read_text()
    assert "Performance (issue 10&#x27;s targets)" in page or "Performance (issue 10's targets)" in page
    assert "1.84x" in page and "grounding_stage_fps.png" in page
    assert (tmp_path / "grounding_stage_fps.png").read_bytes().startswith(b"\x89PNG")
