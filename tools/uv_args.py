"""Print `uv pip install` arguments that mirror this machine's pip configuration (`pip config list` and PIP_*
variables): the same find-links, indexes and constraints, so uv installs the same pinned wheels (e.g. torch from
local disk) that pip would. Prints nothing where pip has no such configuration. Usage: python tools/uv_args.py PY
"""

from __future__ import annotations

import os
import shlex
import subprocess
import sys

# pip's option -> uv's flag; a value may list several, space-separated, as pip allows
FLAGS = {"find-links": "--find-links", "index-url": "--index-url", "extra-index-url": "--extra-index-url",
         "constraint": "--constraint"}


def pip_config(python: str) -> dict[str, str]:
    """Merged pip settings, later files and PIP_* variables winning, as pip reads them."""
    out = subprocess.run([python, "-m", "pip", "config", "list"], capture_output=True, text=True, check=False).stdout
    found: dict[str, str] = {}
    for line in out.splitlines():  # e.g. global.find-links='/opt/wheels' or :env:.find-links='/opt/wheels'
        key, _, value = line.partition("=")
        name = key.rsplit(".", 1)[-1]
        if name in FLAGS and key.split(".")[0] in ("global", "install", ":env:"):
            found[name] = shlex.split(value)[0] if value else ""
    for name in FLAGS:
        env = os.environ.get("PIP_" + name.upper().replace("-", "_"))
        if env:
            found[name] = env
    return found


def main() -> None:
    args = []
    for name, value in pip_config(sys.argv[1] if len(sys.argv) > 1 else sys.executable).items():
        for item in value.split():
            args += [FLAGS[name], item]
    if args:  # pip weighs every index alike; uv's default takes a package from the first index that has it
        args += ["--index-strategy", "unsafe-best-match"]
    print(shlex.join(args))


if __name__ == "__main__":
    main()
