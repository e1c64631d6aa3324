"""A sweep's output folder: its spec, one Parquet part per finished batch, and the table.

Layout::

    OUT/sweep.json          the SweepSpec (what fixes the table)
    OUT/parts/batch-NNNNN.parquet   the rows of each finished batch (written atomically)
    OUT/runs.parquet        every row, by run index, once all batches are in

An interrupted sweep leaves the finished parts; running the same sweep into the same folder
runs only the missing batches. A different spec in an existing folder is refused.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from twin.sweep.sampling import SweepSpec

__all__ = ["SweepStore", "SweepFolderError", "TABLE_NAME"]

TABLE_NAME = "runs.parquet"
"""The sweep's table, one row per run."""


class SweepFolderError(ValueError):
    """The output folder holds another sweep, or a part is unreadable."""


class SweepStore:
    """The output folder of one sweep.

    Parameters
    ----------
    root
        The folder (created if missing).
    spec
        The sweep; if the folder already holds a sweep, it must be this one.
    """

    def __init__(self, root: str | Path, spec: SweepSpec) -> None:
        import pyarrow  # noqa: F401  (fail early with the dependency's own message)

        self.root = Path(root)
        self.spec = spec
        self.root.mkdir(parents=True, exist_ok=True)
        self.parts = self.root / "parts"
        self.parts.mkdir(exist_ok=True)
        path = self.root / "sweep.json"
        mine = spec.to_dict()
        if path.exists():
            try:
                theirs = json.loads(path.read_text())
            except (OSError, json.JSONDecodeError) as exc:
                raise SweepFolderError(f"{path}: unreadable sweep description: {exc}") from exc
            if theirs != json.loads(json.dumps(mine)):
                diff = sorted(k for k in set(mine) | set(theirs)
                              if json.loads(json.dumps(mine.get(k))) != theirs.get(k))
                raise SweepFolderError(f"{self.root} holds another sweep (differs in "
                                       f"{', '.join(diff)}); choose another --out")
        else:
            _atomic_write(path, (json.dumps(mine, indent=2) + "\n").encode())

    def part_path(self, batch: int) -> Path:
        """Path of batch ``batch``'s part."""
        return self.parts / f"batch-{batch:05d}.parquet"

    def done(self) -> set[int]:
        """Ids of the batches whose parts are written."""
        return {int(p.stem.split("-")[1]) for p in self.parts.glob("batch-*.parquet")}

    def write_part(self, batch: int, rows: list[dict[str, Any]]) -> None:
        """Write one batch's rows (atomically: a part is complete or absent)."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        path = self.part_path(batch)
        tmp = path.with_suffix(".tmp")
        pq.write_table(pa.Table.from_pylist(rows), tmp)
        os.replace(tmp, path)

    def table(self) -> Any:
        """Every row so far as one ``pyarrow.Table``, sorted by run index."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        tables = []
        for p in sorted(self.parts.glob("batch-*.parquet")):
            try:
                tables.append(pq.read_table(p))
            except Exception as exc:
                raise SweepFolderError(f"{p}: unreadable part ({exc}); delete it to rerun "
                                       "that batch") from exc
        table = pa.concat_tables(tables, promote_options="permissive")
        return table.sort_by("index")

    def write_table(self) -> Path:
        """Write :data:`TABLE_NAME` from the parts; return its path."""
        import pyarrow.parquet as pq

        path = self.root / TABLE_NAME
        tmp = path.with_suffix(".tmp")
        pq.write_table(self.table(), tmp)
        os.replace(tmp, path)
        return path


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)
