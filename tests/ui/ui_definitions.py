"""The project's definitions with every resource pointed at the folders of one UI test (read from the environment).

`dagster dev` loads this module in its own code-server process, so the folders travel as environment
variables set by the test: VLMIMIC_UI_ROOT (scratch folder) and VLMIMIC_UI_LIBRARY (folder of the demos).
"""

from __future__ import annotations

import os
from pathlib import Path

from vlmimic_pipeline.defs.ingestion import IngestionSettings
from vlmimic_pipeline.defs.io_managers import BundleIOManager
from vlmimic_pipeline.defs.resources import MlflowTracker, ReasonerResource, VideoLibrary
from vlmimic_pipeline.definitions import build_definitions

ROOT = Path(os.environ["VLMIMIC_UI_ROOT"])
LIBRARY = os.environ["VLMIMIC_UI_LIBRARY"]

defs = build_definitions(
    io_manager=BundleIOManager(root=str(ROOT / "artifacts")),
    library=VideoLibrary(roots=[LIBRARY]),
    tracker=MlflowTracker(tracking_uri=f"sqlite:///{ROOT / 'mlflow.db'}", artifact_root=str(ROOT / "mlflow"),
                          experiment="ui-test"),
    reasoner=ReasonerResource(cache_dir=str(ROOT / "reasoner_cache")),
    # the sensor runs under the daemon: keep it away from the project's datasets/incoming
    ingestion=IngestionSettings(incoming=str(ROOT / "incoming"), quarantine=str(ROOT / "quarantine")),
)
