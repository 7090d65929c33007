"""Artifact I/O: schemas, atomic writers and validating readers."""

from pipeline.io.arrays import load_npy, load_safetensors
from pipeline.io.atomic import (
    MARKER,
    atomic_dir,
    atomic_path,
    check_replaceable,
    save_npy,
    save_safetensors,
    write_json,
    write_text,
)
from pipeline.io.schemas import SCHEMAS
from pipeline.io.tables import read_table, to_table, write_table

__all__ = [
    "MARKER", "SCHEMAS", "atomic_dir", "atomic_path", "check_replaceable", "load_npy", "load_safetensors",
    "read_table", "save_npy", "save_safetensors", "to_table", "write_json", "write_table", "write_text",
]
