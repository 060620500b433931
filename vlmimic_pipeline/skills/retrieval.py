"""Nearest-neighbour retrieval over knowledge-bank entries, and an image descriptor for object crops.

A `BankIndex` holds N entries (key, level, kind, text) and their unit text embeddings as one float32
matrix; a query is one matrix-vector product and an ``argpartition`` for the top k. It is stored as a
Parquet table with an explicit schema; the encoder's name and width travel in the schema metadata, so
a loaded index embeds its queries with the encoder that embedded its entries.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from vlmimic_pipeline.io.artifacts import atomic_write_parquet
from vlmimic_pipeline.skills.embedding import DEFAULT_ENCODER, embed_texts, get_encoder

ENTRY_COLUMNS = ("key", "level", "kind", "text")
BANK_INDEX_SCHEMA = pa.schema([
    pa.field("key", pa.string(), nullable=False),
    pa.field("level", pa.string(), nullable=False),      # "high" (task) or "low" (grasp / manipulation)
    pa.field("kind", pa.string(), nullable=False),       # "task", "grasp", or a manipulation family
    pa.field("text", pa.string(), nullable=False),       # what was embedded
    pa.field("embedding", pa.list_(pa.float32()), nullable=False),
])
_METADATA_KEY = b"vlmimic.bank_index"
_FEW_QUERIES = 4


@dataclass(frozen=True)
class Hit:
    key: str
    level: str
    kind: str
    text: str
    score: float        # cosine similarity to the query
    row: int            # position in the index


class BankIndex:
    """Entries and their L2-normalised embeddings (float32, one row per entry)."""

    def __init__(self, entries: Sequence[Mapping], embeddings: np.ndarray, encoder: str):
        embeddings = np.ascontiguousarray(embeddings, dtype=np.float32)
        if embeddings.ndim != 2 or embeddings.shape[0] != len(entries):
            raise ValueError(f"need one embedding row per entry: {len(entries)} entries, "
                             f"embeddings of shape {embeddings.shape}")
        self.columns = {name: np.array([str(e[name]) for e in entries], dtype=object) for name in ENTRY_COLUMNS}
        norms = np.linalg.norm(embeddings, axis=1, keepdims=True)
        # Rescale only rows that are not unit already, so a saved index loads back bit for bit.
        off_unit = (norms > 0) & (np.abs(norms - 1) > 1e-6)
        self.embeddings = np.divide(embeddings, norms, out=embeddings.copy(), where=off_unit)
        self.encoder = encoder

    @classmethod
    def build(cls, entries: Iterable[Mapping], encoder: str = DEFAULT_ENCODER) -> "BankIndex":
        """Embed each entry's ``text`` in one batch; entries need key, level, kind and text."""
        entries = list(entries)
        missing = [name for name in ENTRY_COLUMNS if entries and name not in entries[0]]
        if missing:
            raise ValueError(f"bank entries need {', '.join(ENTRY_COLUMNS)}; missing {', '.join(missing)}")
        dimensions = get_encoder(encoder).dimensions
        vectors = embed_texts([e["text"] for e in entries], encoder) if entries else np.zeros((0, dimensions))
        return cls(entries, vectors, encoder)

    def __len__(self) -> int:
        return self.embeddings.shape[0]

    @property
    def dimensions(self) -> int:
        return self.embeddings.shape[1]

    def embed_queries(self, queries: Sequence[str]) -> np.ndarray:
        return embed_texts(list(queries), self.encoder)

    def search(self, query: str | np.ndarray, k: int = 1, level: str | None = None,
               kind: str | None = None) -> list[Hit]:
        """The ``k`` entries most similar to ``query`` (a text or an embedding), best first,
        optionally only those of one ``level`` / ``kind``."""
        vector = self.embed_queries([query])[0] if isinstance(query, str) else np.asarray(query, np.float32)
        return self.search_vectors(vector[None, :], k, level, kind)[0]

    def search_many(self, queries: Sequence[str], k: int = 1, level: str | None = None,
                    kind: str | None = None) -> list[list[Hit]]:
        """`search` for a batch of texts, embedded together."""
        return self.search_vectors(self.embed_queries(queries), k, level, kind)

    def search_vectors(self, vectors: np.ndarray, k: int = 1, level: str | None = None,
                       kind: str | None = None) -> list[list[Hit]]:
        vectors = np.atleast_2d(np.asarray(vectors, np.float32))
        if vectors.shape[1] != self.dimensions:
            raise ValueError(f"query embeddings have {vectors.shape[1]} dimensions; this index "
                             f"({self.encoder}) has {self.dimensions}")
        if k < 1:
            raise ValueError("k must be at least 1")
        rows = self._rows(level, kind)
        if rows.size == 0:
            return [[] for _ in vectors]
        norms = np.linalg.norm(vectors, axis=1, keepdims=True)
        vectors = np.divide(vectors, norms, out=np.zeros_like(vectors), where=norms > 0)
        scores = similarities(vectors, self.embeddings[rows] if rows.size < len(self) else self.embeddings)
        return [[self._hit(rows[i], score_row[i]) for i in top_k(score_row, k)] for score_row in scores]

    def _rows(self, level: str | None, kind: str | None) -> np.ndarray:
        keep = np.ones(len(self), bool)
        if level is not None:
            keep &= self.columns["level"] == level
        if kind is not None:
            keep &= self.columns["kind"] == kind
        return np.flatnonzero(keep)

    def _hit(self, row: int, score: float) -> Hit:
        return Hit(*(self.columns[name][row] for name in ENTRY_COLUMNS), score=float(score), row=int(row))

    def to_arrow(self) -> pa.Table:
        flat = pa.array(self.embeddings.reshape(-1), pa.float32())
        offsets = pa.array(np.arange(len(self) + 1, dtype=np.int32) * self.dimensions, pa.int32())
        metadata = {_METADATA_KEY: json.dumps({"encoder": self.encoder, "dimensions": self.dimensions}).encode()}
        arrays = [pa.array(list(self.columns[name]), pa.string()) for name in ENTRY_COLUMNS]
        return pa.Table.from_arrays([*arrays, pa.ListArray.from_arrays(offsets, flat)],
                                    schema=BANK_INDEX_SCHEMA.with_metadata(metadata))

    def save(self, path) -> Path:
        """Write the index as one Parquet file, atomically."""
        return atomic_write_parquet(self.to_arrow(), path)

    @classmethod
    def load(cls, path) -> "BankIndex":
        table = pq.read_table(Path(path))
        return cls.from_arrow(table)

    @classmethod
    def from_arrow(cls, table: pa.Table) -> "BankIndex":
        if table.schema.remove_metadata() != BANK_INDEX_SCHEMA:
            raise ValueError(f"not a bank index table: schema {table.schema.remove_metadata()}")
        info = json.loads((table.schema.metadata or {}).get(_METADATA_KEY, b"{}"))
        if "encoder" not in info:
            raise ValueError("bank index table has no encoder metadata")
        dimensions = int(info["dimensions"])
        column = table.column("embedding").combine_chunks()
        lengths = column.value_lengths().to_numpy(zero_copy_only=False)
        if lengths.size and not np.all(lengths == dimensions):
            raise ValueError(f"bank index embeddings must all have {dimensions} values")
        vectors = column.flatten().to_numpy().reshape(len(table), dimensions)
        entries = table.select(list(ENTRY_COLUMNS)).to_pylist()
        return cls(entries, vectors, info["encoder"])


def similarities(queries: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """(q, n) dot products of unit queries with unit rows."""
    if queries.shape[0] <= _FEW_QUERIES:
        # Not BLAS: OpenBLAS worker threads spin after a call and starve the text encoder's torch threads
        # on a small machine (measured 7 ms -> 45 ms per query on 2 cores); a plain loop is ~0.6 ms at 10k.
        return np.einsum("qd,nd->qn", queries, matrix)
    return queries @ matrix.T


def top_k(scores: np.ndarray, k: int) -> np.ndarray:
    """Indices of the ``k`` largest scores, largest first (ties: lower index first)."""
    k = min(k, scores.shape[0])
    if k < scores.shape[0]:
        candidates = np.argpartition(-scores, k - 1)[:k]
    else:
        candidates = np.arange(scores.shape[0])
    return candidates[np.lexsort((candidates, -scores[candidates]))]


# --- image descriptor for object crops ---------------------------------------------------------------

HUE_BINS = 12
GREY_BINS = 4                   # low-saturation pixels go here, by brightness: white / grey / black objects
SATURATION_FLOOR = 0.25
SHAPE_WEIGHT = 0.5              # shape features count less than colour when comparing crops


def describe_image(rgb: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """A unit float32 descriptor of the masked pixels of an RGB crop: a hue histogram of the saturated
    pixels (weighted by saturation), a brightness histogram of the unsaturated ones, and size/shape
    features (sqrt of area fraction, log aspect ratio of the bounding box, fill of the bounding box)."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] < 3:
        raise ValueError(f"expected an HxWx3 RGB image, got shape {rgb.shape}")
    mask = np.ones(rgb.shape[:2], bool) if mask is None else np.asarray(mask).astype(bool)
    if mask.shape != rgb.shape[:2]:
        raise ValueError(f"mask shape {mask.shape} does not match image {rgb.shape[:2]}")
    size = HUE_BINS + GREY_BINS + 3
    if not mask.any():
        return np.zeros(size, np.float32)
    pixels = rgb[..., :3][mask].astype(np.float32)
    if rgb.dtype == np.uint8 or pixels.max() > 1.0:
        pixels /= 255.0
    hue, saturation, value = _hsv(pixels)
    colourful = (saturation >= SATURATION_FLOOR) & (value > 0.1)
    hue_hist = _circular_soft_histogram(hue[colourful], saturation[colourful], HUE_BINS)
    grey_hist = np.bincount(np.minimum((value[~colourful] * GREY_BINS).astype(int), GREY_BINS - 1),
                            minlength=GREY_BINS).astype(float)
    colour = np.concatenate([hue_hist, grey_hist])
    colour /= np.linalg.norm(colour) or 1.0
    rows, cols = np.nonzero(mask)
    height, width = np.ptp(rows) + 1, np.ptp(cols) + 1
    shape = np.array([np.sqrt(mask.sum() / mask.size), np.log(width / height), mask.sum() / (height * width)])
    descriptor = np.concatenate([colour, SHAPE_WEIGHT * shape]).astype(np.float32)
    return descriptor / np.linalg.norm(descriptor)


def _circular_soft_histogram(values: np.ndarray, weights: np.ndarray, bins: int) -> np.ndarray:
    """Histogram of values in [0, 1) on a circle, each value split between its two nearest bin centres,
    so a hue just either side of a bin edge (or of red's wrap-around) lands in the same bins."""
    position = values * bins - 0.5
    lower = np.floor(position)
    upper_share = position - lower
    lower = lower.astype(int) % bins
    return (np.bincount(lower, weights * (1 - upper_share), minlength=bins)
            + np.bincount((lower + 1) % bins, weights * upper_share, minlength=bins))


def _hsv(pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hue in [0, 1), saturation and value in [0, 1] of (n, 3) RGB values in [0, 1]."""
    maximum, minimum = pixels.max(axis=1), pixels.min(axis=1)
    chroma = maximum - minimum
    safe = np.where(chroma > 0, chroma, 1.0)
    r, g, b = pixels.T
    hue = np.where(maximum == r, ((g - b) / safe) % 6,
                   np.where(maximum == g, (b - r) / safe + 2, (r - g) / safe + 4)) / 6.0
    hue = np.where(chroma > 0, hue % 1.0, 0.0)
    saturation = np.where(maximum > 0, chroma / np.where(maximum > 0, maximum, 1.0), 0.0)
    return hue, saturation, maximum
