"""Benchmark: knowledge-bank retrieval with the `minilm` and `hashed` text encoders.

    .venv/bin/python bench/retrieval.py [--entries 10000] [--queries 200]

Builds a `BankIndex` of synthetic entries (task descriptions and subtask steps), then prints for each
encoder: encoding time per text (batched when indexing, one at a time as a query arrives), per-query
latency (mean / p95) of top-1 and top-5 both end to end (embed the query + search) and for the search
alone, and the minilm / hashed ratio of each figure from this same run. Also prints each encoder's
top-1 accuracy on the paraphrase set of tests/skills/test_retrieval.py.
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from pathlib import Path

import numpy as np

VERBS = ["put", "place", "move", "stack", "open", "close", "pull", "push", "press", "pour", "slide", "lift",
         "rotate", "grasp", "insert", "hang", "wipe", "flip", "drop", "turn"]
COLOURS = ["red", "blue", "green", "yellow", "white", "black", "orange", "purple", "small", "large"]
OBJECTS = ["block", "cube", "cup", "mug", "bowl", "drawer", "door", "button", "lid", "bottle", "sponge",
           "handle", "knob", "plate", "box", "peg", "spoon", "towel", "can", "jar"]
PLACES = ["on the plate", "into the bowl", "on the shelf", "onto the table", "next to the box",
          "in the drawer", "by its handle", "to the left", "into the other cup", "off the tray",
          "on the red block", "under the lid", "behind the mug", "to the right", "on the towel",
          "into the basket", "above the plate", "out of the jar", "along the table", "into the slot"]


def synthetic_entries(count: int) -> list[dict]:
    texts = (f"{v} the {c} {o} {p}" for v, c, o, p in itertools.product(VERBS, COLOURS, OBJECTS, PLACES))
    rows = []
    for i, text in enumerate(itertools.islice(texts, count)):
        high = i % 5 == 0
        rows.append({"key": f"entry-{i:05d}", "level": "high" if high else "low",
                     "kind": "task" if high else ("grasp" if i % 2 else "manipulation"), "text": text})
    if len(rows) < count:
        raise ValueError(f"at most {len(rows)} distinct synthetic entries")
    return rows


def timed(fn, *args):
    started = time.perf_counter()
    result = fn(*args)
    return time.perf_counter() - started, result


def latency(samples: list[float]) -> tuple[float, float]:
    return float(np.mean(samples)), float(np.percentile(samples, 95))


def main() -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from tests.skills.test_retrieval import TASK_PARAPHRASES, paraphrase_accuracy
    from vlmimic_pipeline.skills.embedding import embed_texts, get_encoder
    from vlmimic_pipeline.skills.retrieval import BankIndex

    parser = argparse.ArgumentParser()
    parser.add_argument("--entries", type=int, default=10_000)
    parser.add_argument("--queries", type=int, default=200)
    args = parser.parse_args()

    entries = synthetic_entries(args.entries)
    paraphrases = [q for qs in TASK_PARAPHRASES.values() for q in qs]
    queries = list(itertools.islice(itertools.cycle(paraphrases), args.queries))
    figures: dict[str, dict[str, float]] = {}
    for name in ("minilm", "hashed"):
        load_s, encoder = timed(get_encoder, name)
        embed_texts(queries[:8], encoder)                                   # warm-up
        build_s, index = timed(BankIndex.build, entries, name)
        single = [timed(embed_texts, [q], encoder)[0] for q in queries]
        vectors = embed_texts(queries, encoder)
        row = {"load s": load_s, "index build s": build_s, "encode/text batched ms": 1e3 * build_s / len(entries),
               "encode/query ms (mean)": 1e3 * float(np.mean(single))}
        for k in (1, 5):
            end_to_end = [timed(index.search, q, k)[0] for q in queries]
            search_only = [timed(index.search_vectors, v[None, :], k)[0] for v in vectors]
            for label, samples in (("query", end_to_end), ("search", search_only)):
                mean, p95 = latency(samples)
                row[f"top-{k} {label} ms mean"], row[f"top-{k} {label} ms p95"] = 1e3 * mean, 1e3 * p95
        row["paraphrase top-1 acc"] = paraphrase_accuracy(name)[0]
        figures[name] = row

    print(f"bank of {len(entries)} entries, {len(queries)} queries; "
          f"dims minilm {get_encoder('minilm').dimensions}, hashed {get_encoder('hashed').dimensions}")
    print(f"  {'figure':28s} {'minilm':>10s} {'hashed':>10s} {'ratio':>8s}")
    for figure in figures["minilm"]:
        a, b = figures["minilm"][figure], figures["hashed"][figure]
        ratio = f"{a / b:8.1f}" if b > 0 else f"{'-':>8s}"
        print(f"  {figure:28s} {a:10.4f} {b:10.4f} {ratio}")


if __name__ == "__main__":
    main()
