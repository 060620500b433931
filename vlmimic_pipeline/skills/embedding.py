"""Deterministic text embeddings for knowledge retrieval (hashed character trigrams).

Offline and dependency-free; a learned text encoder can replace it behind the same two functions.
"""

from __future__ import annotations

import hashlib

import numpy as np

DIMENSIONS = 256


def embed_text(text: str, dimensions: int = DIMENSIONS) -> np.ndarray:
    vector = np.zeros(dimensions)
    padded = f"  {text.lower().strip()}  "
    for i in range(len(padded) - 2):
        digest = hashlib.blake2b(padded[i:i + 3].encode(), digest_size=8).digest()
        vector[int.from_bytes(digest[:4], "little") % dimensions] += 1.0 if digest[4] & 1 else -1.0
    norm = np.linalg.norm(vector)
    return vector / norm if norm > 0 else vector


def cosine(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    denominator = np.linalg.norm(a) * np.linalg.norm(b)
    return float(a @ b / denominator) if denominator > 0 else 0.0
