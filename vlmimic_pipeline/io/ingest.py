"""Finding demonstration videos and naming their partitions (``<file stem>-<first 8 hex of sha256>``).

Also the two things an ingestion loop needs to be safe against files arriving while it looks:
`is_being_written` (so a half-copied file is left for the next look instead of being quarantined)
and `quarantine` (a move that never overwrites an earlier rejected file and tolerates a file that
another loop already moved).
"""

from __future__ import annotations

import errno
import fcntl
import hashlib
import os
import time
from pathlib import Path

from vlmimic_pipeline.io.artifacts import atomic_write_bytes

VIDEO_SUFFIXES = (".mcap",)


def sha256_file(path, chunk: int = 1 << 20) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        while block := handle.read(chunk):
            digest.update(block)
    return digest.hexdigest()


def partition_key_for(path, sha256: str) -> str:
    """The partition key of a file whose sha256 is already known (e.g. from DemoVideo.info)."""
    return f"{Path(path).stem}-{sha256[:8]}"


def video_partition_key(path) -> str:
    return partition_key_for(path, sha256_file(path))


def _visible(path: Path, root: Path) -> bool:
    """Hidden names (".x.mcap", temp files of atomic writers) are somebody's work in progress."""
    return not any(part.startswith(".") for part in path.relative_to(root).parts)


def find_videos(roots) -> list[Path]:
    """Every video file under the given folders (or the files themselves), sorted; hidden names skipped."""
    found = []
    for root in map(Path, roots):
        if root.is_file() and root.suffix in VIDEO_SUFFIXES:
            found.append(root)
        elif root.is_dir():
            found += [p for p in root.rglob("*")
                      if p.suffix in VIDEO_SUFFIXES and _visible(p, root) and p.is_file()]
    return sorted(found)


def is_being_written(path, settle_seconds: float = 0.0) -> bool:
    """True while some process holds ``path`` open for writing (or it changed < settle_seconds ago).

    Linux answers the first through a read lease, which the kernel refuses while any writer has the
    file open; elsewhere, or on file systems without leases (NFS), only ``settle_seconds`` applies.
    """
    path = Path(path)
    try:
        if settle_seconds > 0 and time.time() - path.stat().st_mtime < settle_seconds:
            return True
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except FileNotFoundError:
        return False
    try:
        fcntl.fcntl(fd, fcntl.F_SETLEASE, fcntl.F_RDLCK)
    except OSError as error:
        return error.errno in (errno.EAGAIN, errno.EBUSY)     # EINVAL/EPERM: leases unsupported here
    else:
        fcntl.fcntl(fd, fcntl.F_SETLEASE, fcntl.F_UNLCK)
        return False
    finally:
        os.close(fd)


def _free_name(folder: Path, name: str) -> Path:
    """``folder/name``, or ``folder/<stem>.<n><suffix>`` if an earlier rejected file holds that name."""
    target = folder / name
    stem, suffix = Path(name).stem, Path(name).suffix
    n = 1
    while target.exists() or (folder / f"{target.name}.reason.txt").exists():
        target = folder / f"{stem}.{n}{suffix}"
        n += 1
    return target


def quarantine(path, folder, reason: str) -> Path | None:
    """Move a rejected input into ``folder`` with a one-line ``<name>.reason.txt`` beside it.

    Returns the new path, or None when the file is already gone (another ingestion loop moved it).
    An earlier rejected file of the same name is kept: the new one gets a numbered name.
    """
    path, folder = Path(path), Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    line = " ".join(str(reason).split()) + "\n"       # one line, whatever the error text held
    for _ in range(100):
        target = _free_name(folder, path.name)
        try:
            # the reason first (atomically), so a quarantined file is never found without one
            atomic_write_bytes(folder / f"{target.name}.reason.txt", line.encode())
            if path.stat().st_dev == folder.stat().st_dev:
                os.link(path, target)             # fails if the name was taken meanwhile: no overwrite
                path.unlink()
            else:
                import shutil

                if target.exists():
                    raise FileExistsError(target)
                shutil.move(os.fspath(path), target)
            return target
        except FileExistsError:
            continue                              # a concurrent quarantine took the name; pick another
        except FileNotFoundError:                 # the source vanished: another loop moved it
            if not target.exists():
                (folder / f"{target.name}.reason.txt").unlink(missing_ok=True)
            return None
    raise RuntimeError(f"{path}: could not find a free name in {folder}")
