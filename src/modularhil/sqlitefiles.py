"""Removing an SQLite database whole: with WAL, its data lives in three files."""

from __future__ import annotations

from pathlib import Path


def remove_database(path: str | Path) -> None:
    """Delete ``path`` and its ``-wal`` and ``-shm`` files (whichever exist), so a new
    database there starts empty instead of picking up an old write-ahead log."""
    for suffix in ("", "-wal", "-shm"):
        Path(str(path) + suffix).unlink(missing_ok=True)
