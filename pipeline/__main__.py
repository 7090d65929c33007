"""`python -m pipeline STAGE …` runs only pipeline/commands/STAGE.py, so a stage imports (and DVC tracks) only
its own code; any other first argument goes to the full `langvideo` app (pipeline/cli.py)."""

import importlib
import importlib.util
import sys


def main() -> None:
    name = sys.argv[1] if len(sys.argv) > 1 else ""
    if name.isidentifier() and importlib.util.find_spec(f"pipeline.commands.{name}") is not None:
        importlib.import_module(f"pipeline.commands.{name}").app(args=sys.argv[2:], prog_name=f"langvideo {name}")
    else:
        from pipeline.cli import main as cli_main

        cli_main()


main()
