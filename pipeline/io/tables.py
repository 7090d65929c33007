"""Parquet tables: validated on write and on read against the one schema of pipeline.io.schemas."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.errors import ArtifactError
from pipeline.io.atomic import atomic_path
from pipeline.io.schemas import SCHEMAS

Rows = list[dict[str, Any]] | dict[str, list[Any]] | pa.Table


def _check(table: pa.Table, schema: pa.Schema, where: str) -> None:
    for field in schema:
        if field.name not in table.column_names:
            raise ArtifactError(f"{where}: missing column '{field.name}' (expected {field.type})")
        got = table.schema.field(field.name).type
        if got != field.type:
            raise ArtifactError(f"{where}: column '{field.name}' has type {got}, expected {field.type}")
    extra = [c for c in table.column_names if c not in schema.names]
    if extra:
        raise ArtifactError(f"{where}: unexpected columns {extra}; the schema has {schema.names}")


def to_table(rows: Rows, schema_name: str) -> pa.Table:
    """Build a table of the named schema from row dicts or column lists, with types cast exactly."""
    schema = SCHEMAS[schema_name]
    if isinstance(rows, pa.Table):
        return rows.select(schema.names).cast(schema)
    try:
        if isinstance(rows, dict):
            return pa.table({n: rows[n] for n in schema.names}, schema=schema)
        return pa.Table.from_pylist(rows, schema=schema)
    except (KeyError, pa.ArrowInvalid, pa.ArrowTypeError) as exc:
        raise ArtifactError(f"rows for table '{schema_name}' do not fit its schema: {exc}") from exc


def write_table(path: str | Path, rows: Rows, schema_name: str) -> None:
    table = to_table(rows, schema_name)
    _check(table, SCHEMAS[schema_name], str(path))
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)


def read_table(path: str | Path, schema_name: str) -> pa.Table:
    """Read a Parquet table and check it column by column; errors name the file and column."""
    path = Path(path)
    if not path.is_file():
        raise ArtifactError(f"{path}: file not found; run the stage that writes it (dvc repro)")
    try:
        table = pq.read_table(path)
    except (pa.ArrowInvalid, OSError) as exc:
        raise ArtifactError(f"{path}: not a readable Parquet file ({exc}); delete it and rerun its stage") from exc
    _check(table, SCHEMAS[schema_name], str(path))
    return table
