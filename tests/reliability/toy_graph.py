"""Three chained assets on the project's BundleIOManager; asset b kills its process when CRASH_IN=b."""

from __future__ import annotations

import os
import signal

import dagster as dg
import pandas as pd

from vlmimic_pipeline.defs.io_managers import BundleIOManager
from vlmimic_pipeline.io.artifacts import ArtifactBundle


@dg.asset(code_version="a-1")
def a() -> ArtifactBundle:
    return ArtifactBundle(tables={"t": pd.DataFrame({"x": [1, 2, 3]})}, doc={"stage": "a"})


@dg.asset(code_version="b-1")
def b(a: ArtifactBundle) -> ArtifactBundle:
    if os.environ.get("CRASH_IN") == "b":
        print("ready", flush=True)
        os.kill(os.getpid(), signal.SIGKILL)         # a worker killed mid-run, no cleanup of any kind
    return ArtifactBundle(tables={"t": a.tables["t"].assign(y=lambda t: t.x * 2)}, doc={"stage": "b"})


@dg.asset(code_version="c-1")
def c(b: ArtifactBundle) -> ArtifactBundle:
    return ArtifactBundle(tables={"t": b.tables["t"].assign(z=lambda t: t.y + 1)}, doc={"stage": "c"})


def toy_definitions(root: str) -> dg.Definitions:
    return dg.Definitions(assets=[a, b, c], resources={"io_manager": BundleIOManager(root=root)})
