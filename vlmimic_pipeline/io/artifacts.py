"""Atomic artifact storage (DESIGN §4.2): files, Parquet tables and whole bundles (no Dagster here).

Every write goes to a temporary sibling, is fsynced and then renamed into place, so a reader never
sees a half-written artifact and a crash leaves the previous good one.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import uuid
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

DOC_NAME = "doc.json"
MANIFEST_NAME = "_bundle.json"  # lists tables and files, so a stored "x.parquet" file is not taken for a table
_RESERVED = {DOC_NAME, MANIFEST_NAME}


def fsync_dir(folder: Path) -> None:
    """Make a rename inside ``folder`` durable."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # some filesystems refuse fsync on directories; the rename is still atomic
    finally:
        os.close(fd)


def _temp_sibling(path: Path) -> Path:
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    return Path(name)


def _replace_into(temp: Path, path: Path) -> Path:
    os.replace(temp, path)
    fsync_dir(path.parent)
    return path


@contextmanager
def atomic_stream(path: Path):
    """A binary stream to a temp sibling of ``path``; on success fsynced and moved into place, else removed."""
    path.parent.mkdir(parents=True, exist_ok=True)
    temp = _temp_sibling(path)
    try:
        with open(temp, "wb") as stream:
            yield stream
            stream.flush()
            os.fsync(stream.fileno())
        _replace_into(temp, path)
    except BaseException:
        temp.unlink(missing_ok=True)
        raise


def atomic_write_bytes(path, data: bytes) -> Path:
    """Write `data` to `path` atomically (temp in the same folder, fsync, os.replace, fsync folder)."""
    path = Path(path)
    with atomic_stream(path) as stream:
        stream.write(data)
    return path


def atomic_copy(src, dst) -> Path:
    """Copy a file to `dst` atomically."""
    src, dst = Path(src), Path(dst)
    with open(src, "rb") as source, atomic_stream(dst) as target:
        shutil.copyfileobj(source, target, 1 << 20)
    return dst


def to_arrow(table: pa.Table | pd.DataFrame, schema: pa.Schema | None = None) -> pa.Table:
    """A DataFrame or Table as an Arrow table, conformed to `schema` (same columns, cast) when given."""
    if isinstance(table, pd.DataFrame):
        if schema is None:
            return pa.Table.from_pandas(table, preserve_index=False)
        _check_columns(list(table.columns), schema)
        return pa.Table.from_pandas(table, schema=schema, preserve_index=False)
    if not isinstance(table, pa.Table):
        raise TypeError(f"expected a pandas DataFrame or pyarrow Table, got {type(table).__name__}")
    if schema is None:
        return table
    _check_columns(table.column_names, schema)
    return table.select(schema.names).cast(schema)


def _check_columns(columns: list, schema: pa.Schema) -> None:
    missing = [name for name in schema.names if name not in columns]
    extra = [name for name in columns if name not in schema.names]
    if missing or extra:
        raise ValueError(f"table does not match its schema: missing columns {missing}, unexpected columns {extra}")


def atomic_write_parquet(table: pa.Table | pd.DataFrame, path, schema: pa.Schema | None = None) -> Path:
    """Write a Parquet file atomically; with `schema`, the table must have exactly its columns."""
    path = Path(path)
    arrow = to_arrow(table, schema)  # convert first: a table that fails to serialise leaves no trace
    with atomic_stream(path) as stream:
        pq.write_table(arrow, stream)
    return path


def read_parquet(path) -> pd.DataFrame:
    return pq.read_table(Path(path)).to_pandas()


@dataclass
class ArtifactBundle:
    """What every asset returns: named Parquet tables, named files (bytes or a Path to copy), a JSON doc."""

    tables: dict[str, pd.DataFrame] = field(default_factory=dict)
    files: dict[str, bytes | Path] = field(default_factory=dict)  # names may include sub-folders "png/a.png"
    doc: dict = field(default_factory=dict)  # JSON-serialisable
    path: Path | None = None  # set when loaded from / saved to disk

    def file_path(self, name: str) -> Path:
        """Path on disk of a stored file (after save/load, or a file given by Path)."""
        if name not in self.files:
            raise KeyError(f"no file {name!r} in bundle; files: {sorted(self.files)}")
        value = self.files[name]
        if isinstance(value, Path):
            return value
        if self.path is None:
            raise ValueError(f"file {name!r} is held in memory; save the bundle to get a path")
        return self.path / name

    def read_file(self, name: str) -> bytes:
        if name not in self.files:
            raise KeyError(f"no file {name!r} in bundle; files: {sorted(self.files)}")
        value = self.files[name]
        if isinstance(value, (bytes, bytearray, memoryview)):
            return bytes(value)
        return Path(value).read_bytes()

    @property
    def rows(self) -> int:
        """Total rows over all tables."""
        return int(sum(len(table) for table in self.tables.values()))


def _check_names(bundle: ArtifactBundle) -> None:
    for name in bundle.tables:
        if not name or "/" in name or "\\" in name or name.startswith("."):
            raise ValueError(f"bad table name {name!r}: use a plain name without folders")
    table_files = {f"{name}.parquet" for name in bundle.tables}
    for name in bundle.files:
        parts = PurePosixPath(name).parts
        if not name or "\\" in name or PurePosixPath(name).is_absolute() or any(p in ("..", ".") for p in parts):
            raise ValueError(f"bad file name {name!r}: use a relative path without '..'")
        if name in _RESERVED or name in table_files:
            raise ValueError(f"file name {name!r} collides with the bundle's own files")


def save_bundle(bundle: ArtifactBundle, folder, schemas: dict[str, pa.Schema] | None = None) -> Path:
    """Write the bundle to `folder` as a whole: build a temp sibling, then swap it in.

    Tables whose name is in `schemas` are written with that schema. On failure the previous bundle at
    `folder` (if any) is untouched. Sets `bundle.path` and points in-memory files at their stored copies.
    """
    folder = Path(folder)
    schemas = schemas or {}
    _check_names(bundle)
    doc_text = json.dumps(bundle.doc, indent=2, sort_keys=True, allow_nan=False)
    folder.parent.mkdir(parents=True, exist_ok=True)
    token = uuid.uuid4().hex[:12]
    staging = folder.parent / f".{folder.name}.new-{token}"
    staging.mkdir()
    try:
        for name, table in bundle.tables.items():
            try:
                atomic_write_parquet(table, staging / f"{name}.parquet", schemas.get(name))
            except Exception as error:
                error.add_note(f"while writing table {name!r} of bundle {folder}")
                raise
        for name, value in bundle.files.items():
            target = staging / name
            if isinstance(value, (bytes, bytearray, memoryview)):
                atomic_write_bytes(target, bytes(value))
            elif isinstance(value, (str, os.PathLike)):
                atomic_copy(value, target)
            else:
                raise TypeError(f"file {name!r} must be bytes or a Path, got {type(value).__name__}")
        manifest = {"tables": sorted(bundle.tables), "files": sorted(bundle.files), "format": 1}
        atomic_write_bytes(staging / DOC_NAME, doc_text.encode())
        atomic_write_bytes(staging / MANIFEST_NAME, json.dumps(manifest, indent=2).encode())
        for sub in sorted({p.parent for p in staging.rglob("*") if p.is_file()}, reverse=True):
            fsync_dir(sub)
        _swap_in(staging, folder, token)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    bundle.path = folder
    bundle.files = {name: folder / name for name in bundle.files}
    return folder


def _swap_in(staging: Path, folder: Path, token: str) -> None:
    """Rename the old bundle aside, the new one in, then delete the old one."""
    old = folder.parent / f".{folder.name}.old-{token}"
    had_old = folder.exists()
    if had_old:
        os.rename(folder, old)
    try:
        os.rename(staging, folder)
    except BaseException:
        if had_old:
            os.rename(old, folder)  # put the previous good bundle back
        raise
    fsync_dir(folder.parent)
    for stale in _aside_copies(folder):  # this one, and any left by an interrupted earlier swap
        shutil.rmtree(stale, ignore_errors=True)


def _aside_copies(folder: Path) -> list[Path]:
    """Previous bundles renamed aside by a swap that was interrupted, newest first."""
    return sorted(folder.parent.glob(f".{folder.name}.old-*"), key=lambda p: p.stat().st_mtime, reverse=True)


def load_bundle(folder) -> ArtifactBundle:
    """Read a bundle: tables as DataFrames, files as Paths into the folder (read lazily)."""
    folder = Path(folder)
    source = folder
    if not (folder / DOC_NAME).is_file():
        # A crash between the two renames of a swap leaves only the old bundle, renamed aside.
        aside = [p for p in _aside_copies(folder) if (p / DOC_NAME).is_file()] if folder.parent.is_dir() else []
        if not aside:
            raise FileNotFoundError(f"{folder}: no artifact bundle here (missing {DOC_NAME})")
        source = aside[0]
    doc = json.loads((source / DOC_NAME).read_text())
    manifest_path = source / MANIFEST_NAME
    if manifest_path.is_file():
        manifest = json.loads(manifest_path.read_text())
        table_names, file_names = manifest["tables"], manifest["files"]
    else:  # a bundle written by hand: top-level *.parquet are tables, everything else files
        table_names = sorted(p.stem for p in source.glob("*.parquet"))
        file_names = sorted(
            p.relative_to(source).as_posix()
            for p in source.rglob("*")
            if p.is_file() and p.name not in _RESERVED and not (p.parent == source and p.suffix == ".parquet")
        )
    tables = {name: read_parquet(source / f"{name}.parquet") for name in table_names}
    files: dict[str, bytes | Path] = {name: source / name for name in file_names}
    return ArtifactBundle(tables=tables, files=files, doc=doc, path=source)
