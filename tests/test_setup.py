"""The set-up's uv path: tools/uv_args.py hands uv the same find-links, indexes and constraints pip would use."""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _uv_args(env: dict[str, str]) -> list[str]:
    base = {k: v for k, v in os.environ.items() if not k.startswith("PIP_")}
    out = subprocess.run([sys.executable, str(ROOT / "tools" / "uv_args.py"), sys.executable], env={**base, **env},
                         capture_output=True, text=True, check=True).stdout
    return shlex.split(out)


def test_no_pip_configuration_gives_no_uv_arguments() -> None:
    assert _uv_args({"PIP_CONFIG_FILE": os.devnull}) == []  # pip reads no file: uv keeps its own defaults


def test_pip_variables_become_uv_flags_with_pip_s_index_strategy(tmp_path: Path) -> None:
    constraints = tmp_path / "c.txt"
    constraints.write_text("torch<=2.14.1\n")
    args = _uv_args({"PIP_CONFIG_FILE": os.devnull, "PIP_FIND_LINKS": "/opt/w1 /opt/w2",
                     "PIP_EXTRA_INDEX_URL": "file:///opt/simple", "PIP_CONSTRAINT": str(constraints)})
    pairs = sorted(zip(args[::2], args[1::2], strict=True))
    assert pairs == [("--constraint", str(constraints)), ("--extra-index-url", "file:///opt/simple"),
                     ("--find-links", "/opt/w1"), ("--find-links", "/opt/w2"),
                     ("--index-strategy", "unsafe-best-match")]


def test_a_pip_config_file_is_read_as_pip_reads_it(tmp_path: Path) -> None:
    conf = tmp_path / "pip.conf"
    conf.write_text("[global]\nfind-links = /opt/wheels\nindex-url = https://example.org/simple\n")
    args = _uv_args({"PIP_CONFIG_FILE": str(conf)})
    pairs = dict(zip(args[::2], args[1::2], strict=True))
    assert pairs["--find-links"] == "/opt/wheels" and pairs["--index-url"] == "https://example.org/simple"
