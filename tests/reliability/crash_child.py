"""Child processes the crash-safety tests SIGKILL at chosen moments (run as `python -m ...`).

    crash_child stream PATH        write PATH through atomic_stream, 1 MiB at a time, forever
    crash_child bundle FOLDER      save_bundle, killed after its first staged file
    crash_child swap FOLDER        save_bundle, killed between the two renames of the swap
    crash_child graph HOME ROOT    materialise the toy graph; with CRASH_IN=b the asset b kills the process
Each prints "ready" on stdout (flushed) just before the moment it waits to be killed at.
"""

from __future__ import annotations

import os
import signal
import sys
import time
from pathlib import Path

import pandas as pd


def bundle(version: str):
    from vlmimic_pipeline.io.artifacts import ArtifactBundle

    table = pd.DataFrame({"frame": list(range(50)), "value": [float(i) * (2 if version == "new" else 1)
                                                              for i in range(50)]})
    return ArtifactBundle(tables={"rows": table}, files={"a.bin": version.encode() * 1000,
                                                          "sub/b.txt": f"{version}\n".encode()},
                          doc={"version": version})


def die() -> None:
    print("ready", flush=True)
    os.kill(os.getpid(), signal.SIGKILL)


def main(argv: list[str]) -> None:
    from vlmimic_pipeline.io import artifacts

    mode, target = argv[0], Path(argv[1])
    if mode == "stream":
        with artifacts.atomic_stream(target) as stream:
            stream.write(b"N" * (1 << 20))
            stream.flush()
            print("ready", flush=True)
            while True:                      # keep writing until killed
                stream.write(b"N" * (1 << 20))
                time.sleep(0.05)
    elif mode == "bundle":
        original = artifacts.atomic_write_bytes
        calls = []

        def write_then_die(path, data):
            result = original(path, data)
            calls.append(path)
            die()
            return result

        artifacts.atomic_write_bytes = write_then_die
        artifacts.save_bundle(bundle("new"), target)
    elif mode == "swap":
        real_rename = os.rename
        renames = []

        def rename_then_die(src, dst):
            real_rename(src, dst)
            renames.append(dst)
            if len(renames) == 1:            # the old bundle is aside, the new one not yet in place
                die()

        artifacts.os.rename = rename_then_die
        artifacts.save_bundle(bundle("new"), target)
    elif mode == "graph":
        import dagster as dg

        from tests.reliability.toy_graph import toy_definitions
        from vlmimic_pipeline.defs.runner import GraphRunner

        target.mkdir(parents=True, exist_ok=True)
        instance = dg.DagsterInstance.local_temp(str(target))
        runner = GraphRunner(toy_definitions(argv[2]), instance)
        runner.materialise(["a", "b", "c"], None, "toy")
        summary = runner.summary
        print("summary", ",".join(summary.materialised), "|", ",".join(summary.up_to_date), "|",
              ",".join(summary.failed), flush=True)
    else:
        raise SystemExit(f"unknown mode {mode}")


if __name__ == "__main__":
    main(sys.argv[1:])
