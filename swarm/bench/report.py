"""What the benches share: latency statistics, a plain text table, the JSON file, the sizes option.

Kept apart from the benches so that their modules hold only what they measure.

>>> print(table(["kind", "rate"], [["raw", "1,000"], ["symbols", "900"]]))
kind      rate
-------  -----
raw      1,000
symbols    900
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np


def latency_stats(latencies_ns: Sequence[int]) -> dict[str, float]:
    """Median, p99 and max of one-way latencies, in microseconds.

    >>> latency_stats([1000, 2000, 3000])["median_us"]
    2.0
    """
    values = np.asarray(latencies_ns, dtype=np.float64) / 1e3
    if values.size == 0:
        raise ValueError("no latency samples: nothing arrived in the latency phase")
    return {
        "count": int(values.size),
        "median_us": float(np.median(values)),
        "p99_us": float(np.percentile(values, 99)),
        "max_us": float(values.max()),
    }


def table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """Columns padded to their widest cell: the first (names) left-aligned, the others (numbers) right."""
    cells = [list(header), *[list(row) for row in rows]]
    widths = [max(len(row[i]) for row in cells) for i in range(len(header))]

    def line(row: Sequence[str]) -> str:
        parts = [row[0].ljust(widths[0])] + [
            cell.rjust(w) for cell, w in zip(row[1:], widths[1:], strict=True)
        ]
        return "  ".join(parts).rstrip()

    return "\n".join([line(header), "  ".join("-" * w for w in widths), *map(line, cells[1:])])


def write_json(path: str | Path, data: dict) -> Path:
    """Write ``data`` as indented JSON, making the folder if needed; return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=2) + "\n")
    return path


def sizes_type(smallest: int, example: str, unit: str = "robot") -> Callable[[str], tuple[int, ...]]:
    """An argparse type for ``--sizes N,N,...``: sizes (of swarms, or ``unit``: of batches of
    copies), each at least ``smallest``.

    >>> sizes_type(1, "16", "copy")("0")
    Traceback (most recent call last):
    argparse.ArgumentTypeError: every size must be at least 1 copy, got '0'
    """

    def parse(text: str) -> tuple[int, ...]:
        try:
            sizes = tuple(int(part) for part in text.split(","))
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected sizes like {example}, got {text!r}") from None
        if not sizes or min(sizes) < smallest:
            units = unit if smallest == 1 else {"copy": "copies"}.get(unit, f"{unit}s")
            raise argparse.ArgumentTypeError(f"every size must be at least {smallest} {units}, got {text!r}")
        return sizes

    return parse
