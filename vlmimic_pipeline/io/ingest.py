"""Finding demonstration videos and naming their partitions (``<file stem>-<first 8 hex of sha256>``)."""

from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

VIDEO_SUFFIXES = (".mcap",)


def sha256_file(path, chunk: int = 1 << 20) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        while block := handle.read(chunk):
            digest.update(block)
    return digest.hexdigest()


def video_partition_key(path) -> str:
    return f"{Path(path).stem}-{sha256_file(path)[:8]}"


def find_videos(roots) -> list[Path]:
    """Every video file under the given folders (or the files themselves), sorted."""
    found = []
    for root in map(Path, roots):
        if root.is_file() and root.suffix in VIDEO_SUFFIXES:
            found.append(root)
        elif root.is_dir():
            found += [p for p in root.rglob("*") if p.suffix in VIDEO_SUFFIXES and p.is_file()]
    return sorted(found)


def quarantine(path, folder, reason: str) -> Path:
    """Move a rejected input into ``folder`` with a ``<name>.reason.txt`` beside it."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    target = folder / Path(path).name
    shutil.move(os.fspath(path), target)
    (folder / f"{target.name}.reason.txt").write_text(reason.rstrip() + "\n")
    return target
