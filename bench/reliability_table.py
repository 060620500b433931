"""Render docs/reliability.md from the reliability tests' case records.

    .venv/bin/python bench/reliability_table.py            # runs tests/reliability, then writes the doc
    .venv/bin/python bench/reliability_table.py --cases DIR # renders records an earlier run left in DIR

Each test under tests/reliability/ writes one JSON record per case it proved (area, what was tried,
what was observed, the test's node id) after its assertions held; a test that failed leaves no
record, and its rows are listed as failing from the JUnit report.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "reliability.md"
AREAS = ("bad input", "crash safety", "concurrency", "untrusted model output", "fuzzing", "services and secrets")
INTRO = """# Reliability and security

What the pipeline was shown to withstand: bad input files, killed workers, concurrent writers,
hostile model output, fuzzed inputs and leaked secrets (issue 9). Every row below was produced by a
test under `tests/reliability/` that CI runs (`make test`); the *observed* column is what the code
actually answered in that run, recorded by the test after its assertions held. Regenerate with
`.venv/bin/python bench/reliability_table.py`.

Every bad file below is answered by one `VideoFormatError` whose message starts with the file's path;
the ingestion sensor moves it to `datasets/quarantine/` with a one-line `<name>.reason.txt` holding
that message, and the other videos of the same tick become partitions as usual
(`test_sensor_quarantines_every_bad_input_and_keeps_the_good_one`).
"""


def run_tests(cases: Path, junit: Path) -> int:
    env = {**os.environ, "VLMIMIC_RELIABILITY_CASES": str(cases)}
    command = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(ROOT / "tests" / "reliability"),
               f"--junitxml={junit}"]
    return subprocess.call(command, cwd=ROOT, env=env)


def failures(junit: Path) -> list[str]:
    if not junit.is_file():
        return []
    failed = []
    for case in ET.parse(junit).getroot().iter("testcase"):
        if case.find("failure") is not None or case.find("error") is not None:
            failed.append(f"{case.get('classname')}::{case.get('name')}")
    return failed


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def render(cases: Path, failed: list[str], test_run: str) -> str:
    records = [json.loads(p.read_text()) for p in sorted(cases.glob("*.json"))]
    order = {area: i for i, area in enumerate(AREAS)}
    records.sort(key=lambda r: (order.get(r["area"], len(AREAS)), r["test"], r["attempted"]))
    lines = [INTRO, f"{len(records)} cases; {test_run}.", ""]
    for area in sorted({r["area"] for r in records}, key=lambda a: order.get(a, len(AREAS))):
        lines += [f"## {area[0].upper()}{area[1:]}", "", "| tried / injected / attempted | observed | test |",
                  "| --- | --- | --- |"]
        for r in (r for r in records if r["area"] == area):
            test = r["test"].split("::", 1)[-1]
            lines.append(f"| {_cell(r['attempted'])} | {_cell(r['observed'])} | `{_cell(test)}` |")
        lines.append("")
    if failed:
        lines += ["## Failing in this run", ""] + [f"- `{name}`" for name in failed] + [""]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", help="render the records in this folder instead of running the tests")
    parser.add_argument("--out", default=str(DOC))
    args = parser.parse_args()
    if args.cases:
        cases, failed, summary = Path(args.cases), [], "rendered from an earlier run's records"
    else:
        folder = Path(tempfile.mkdtemp(prefix="reliability-"))
        cases, junit = folder / "cases", folder / "junit.xml"
        cases.mkdir()
        code = run_tests(cases, junit)
        failed = failures(junit)
        summary = "all tests passed" if code == 0 else f"pytest exited {code}; {len(failed)} failing"
    Path(args.out).write_text(render(cases, failed, summary))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
