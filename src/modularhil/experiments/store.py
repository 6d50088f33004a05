"""Results on disk: one Parquet file per cell, written atomically, then combined.

A run writes ``cells/<key>.parquet`` as each cell finishes (temporary file, then
rename), so an interrupted run loses nothing it finished and a rerun skips it.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pandas as pd

from modularhil.experiments.cells import COLUMNS, METHOD_COLUMNS, WORLD_COLUMNS
from modularhil.sim.engine import METRICS

GROUP_COLUMNS = [*WORLD_COLUMNS, *METHOD_COLUMNS]


def write_cell(path: Path, columns: dict[str, list[Any]]) -> None:
    """Write one cell's rows atomically."""
    path.parent.mkdir(parents=True, exist_ok=True)
    df = pd.DataFrame({c: columns[c] for c in COLUMNS})
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    df.to_parquet(tmp, index=False)
    os.replace(tmp, path)


def read_cells(paths: list[Path]) -> pd.DataFrame:
    if not paths:
        return pd.DataFrame({c: [] for c in COLUMNS})
    return pd.concat([pd.read_parquet(p) for p in paths], ignore_index=True)


def summarise(trials: pd.DataFrame) -> pd.DataFrame:
    """Per cell and metric: mean, median and quartiles (numpy's linear percentiles)."""
    g = trials.groupby(GROUP_COLUMNS, sort=False, dropna=False)
    parts = {}
    for m in METRICS:
        s = g[m]
        parts[f"{m}_mean"] = s.mean()
        parts[f"{m}_median"] = s.median()
        parts[f"{m}_q1"] = s.quantile(0.25)
        parts[f"{m}_q3"] = s.quantile(0.75)
    out = pd.DataFrame(parts)
    out["trials"] = g.size()
    return out.reset_index()


def write_atomic_csv(df: pd.DataFrame, path: Path) -> None:
    tmp = path.with_name(path.name + ".tmp")
    df.to_csv(tmp, index=False)
    os.replace(tmp, path)


def write_atomic_parquet(df: pd.DataFrame, path: Path) -> None:
    tmp = path.with_name(path.name + ".tmp")
    df.to_parquet(tmp, index=False)
    os.replace(tmp, path)
