"""Workers SIGKILLed mid-write: the previous artifact survives, no partial file at a final path, reruns
are byte-identical, and a run killed mid-way resumes from the cached assets."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.reliability.crash_child import bundle
from vlmimic_pipeline.io.artifacts import atomic_write_bytes, load_bundle, save_bundle

ROOT = Path(__file__).resolve().parents[2]


def kill_at_ready(*args: str, env: dict | None = None, timeout: float = 120) -> subprocess.CompletedProcess:
    """Run crash_child; it kills itself (or is killed here) once it says "ready"."""
    process = subprocess.Popen([sys.executable, "-m", "tests.reliability.crash_child", *args], cwd=ROOT,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env={**os.environ, **(env or {})})
    line = process.stdout.readline()
    if process.poll() is None:
        process.kill()                     # SIGKILL: no finally blocks, no atexit, no flush
    out, err = process.communicate(timeout=timeout)
    assert line.strip() == "ready", f"child never got ready: {line!r} {err[-2000:]}"
    assert process.returncode == -9, (process.returncode, err[-2000:])
    return subprocess.CompletedProcess(process.args, process.returncode, line + out, err)


def files_of(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_sigkill_while_streaming_a_file_keeps_the_previous_one(tmp_path, record_case):
    target = tmp_path / "artifact.bin"
    atomic_write_bytes(target, b"previous good artifact")
    kill_at_ready("stream", str(target))
    assert target.read_bytes() == b"previous good artifact"
    leftovers = sorted(p.name for p in tmp_path.iterdir() if p != target)
    assert all(name.startswith(".artifact.bin.") and name.endswith(".tmp") for name in leftovers)
    record_case("crash safety", "worker SIGKILLed while streaming a file artifact (atomic_stream, >1 MiB written)",
                f"previous artifact intact; no partial file at the final path; {len(leftovers)} hidden temp "
                "sibling left (never read as an artifact)")


@pytest.mark.parametrize("moment", ["bundle", "swap"])
def test_sigkill_while_saving_a_bundle_keeps_the_previous_one(tmp_path, moment, record_case):
    folder = tmp_path / "asset" / "partition"
    save_bundle(bundle("old"), folder)
    before = files_of(folder)
    kill_at_ready(moment, str(folder))
    survivor = load_bundle(folder)            # after a kill between the renames this is the copy set aside
    assert survivor.doc == {"version": "old"} and survivor.read_file("a.bin") == b"old" * 1000
    assert survivor.tables["rows"]["value"].tolist() == [float(i) for i in range(50)]
    if moment == "bundle":
        assert files_of(folder) == before
    else:
        assert not folder.exists()            # the window between the two renames
    save_bundle(bundle("new"), folder)        # the rerun
    assert load_bundle(folder).doc == {"version": "new"}
    assert not list(folder.parent.glob(".partition.old-*"))
    what = ("after the first staged file" if moment == "bundle" else
            "between the swap's two renames (old bundle set aside, new one not yet in place)")
    record_case("crash safety", f"worker SIGKILLed while saving a bundle, {what}",
                "the previous bundle loads unchanged" + (" from where the swap set it aside" if moment == "swap"
                                                        else "") + "; the rerun replaces it and removes the aside copy")


def test_rerun_writes_byte_identical_bundles(tmp_path, record_case):
    first, second = tmp_path / "first", tmp_path / "second"
    save_bundle(bundle("new"), first)
    save_bundle(bundle("new"), second)
    a, b = files_of(first), files_of(second)
    assert a == b and "rows.parquet" in a
    record_case("crash safety", "the same bundle saved twice (rerun)",
                f"{len(a)} files, byte-identical (Parquet, files, doc.json, manifest)")


def test_a_run_killed_mid_way_resumes_from_the_cached_assets(tmp_path, record_case):
    home, root = tmp_path / "dagster_home", tmp_path / "artifacts"
    kill_at_ready("graph", str(home), str(root), env={"CRASH_IN": "b"})
    a_files = files_of(root / "a" / "__all__")
    assert a_files and not (root / "b").exists()
    resumed = subprocess.run([sys.executable, "-m", "tests.reliability.crash_child", "graph", str(home), str(root)],
                             cwd=ROOT, capture_output=True, text=True, timeout=300,
                             env={k: v for k, v in os.environ.items() if k != "CRASH_IN"})
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    summary = next(line for line in resumed.stdout.splitlines() if line.startswith("summary "))
    materialised, up_to_date, failed = (part.strip() for part in summary[len("summary "):].split("|"))
    assert materialised == "b[toy],c[toy]" and up_to_date == "a[toy]" and failed == ""
    assert files_of(root / "a" / "__all__") == a_files
    assert load_bundle(root / "c" / "__all__").tables["t"]["z"].tolist() == [3, 5, 7]
    record_case("crash safety", "run SIGKILLed inside asset b of a -> b -> c (SQLite instance, BundleIOManager)",
                "the rerun (GraphRunner) found a up to date and materialised only b and c; a's artifact untouched")
