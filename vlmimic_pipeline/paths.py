"""Where the project's folders are (DESIGN §2); defaults for resources, never read at import by libraries."""

from __future__ import annotations

from pathlib import Path

PROJECT_ROOT = Path(__file__).resolve().parents[1]
DATASETS = PROJECT_ROOT / "datasets"
DAGSTER_HOME = PROJECT_ROOT / "dagster_home"
