"""LLM response cache: one Parquet file, rewritten atomically after every new answer (docs/design.md §2)."""

from __future__ import annotations

import hashlib
import json
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.errors import ArtifactError
from pipeline.io import atomic_path

SCHEMA = pa.schema([(name, pa.string()) for name in
                    ("key", "backend", "model", "prompt", "params", "response", "created_utc")])


def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=False)


class ResponseCache:
    """Answers keyed by sha256(backend, model, prompt, sampling params); survives crashes answer by answer."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._rows: dict[str, dict[str, str]] = {}
        if self.path.exists():
            self._load()

    @staticmethod
    def key(backend: str, model: str, prompt: str, params: dict[str, Any]) -> str:
        """sha256 hex of the canonical JSON of the four parts that decide an answer."""
        blob = _canonical({"backend": backend, "model": model, "prompt": prompt, "params": params})
        return hashlib.sha256(blob.encode("utf-8")).hexdigest()

    def _load(self) -> None:
        hint = "delete it to start an empty cache"
        try:
            table = pq.read_table(self.path)
        except (pa.ArrowException, OSError) as exc:
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise ArtifactError(f"{self.path}: not a readable LLM response cache ({reason}); {hint}") from exc
        if table.schema.names != SCHEMA.names or any(f.type != pa.string() for f in table.schema):
            raise ArtifactError(f"{self.path}: LLM response cache has columns {table.schema.names} "
                                f"({', '.join(str(f.type) for f in table.schema)}), expected string columns "
                                f"{SCHEMA.names}; {hint}")
        for row in table.to_pylist():
            if any(v is None for v in row.values()):
                raise ArtifactError(f"{self.path}: LLM response cache has a null in row {row['key']!r}; {hint}")
            self._rows[row["key"]] = row

    def __len__(self) -> int:
        return len(self._rows)

    def __contains__(self, key: str) -> bool:
        return key in self._rows

    def get(self, key: str) -> str | None:
        """The cached response for `key`, or None."""
        row = self._rows.get(key)
        return None if row is None else row["response"]

    def put(self, backend: str, model: str, prompt: str, params: dict[str, Any], response: str) -> str:
        """Store one answer and rewrite the file at once (temp file + rename); returns its key."""
        key = self.key(backend, model, prompt, params)
        self._rows[key] = {"key": key, "backend": backend, "model": model, "prompt": prompt,
                           "params": _canonical(params), "response": response,
                           "created_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")}
        table = pa.Table.from_pylist(list(self._rows.values()), schema=SCHEMA)
        with atomic_path(self.path) as tmp:
            pq.write_table(table, tmp)
        return key
