"""``python -m flexarm_planner.trainer ARGS`` == ``flexarm train ARGS`` (an entry point: it sits on
top of the command line like the ``flexarm`` script)."""
import sys

from flexarm_planner.cli import main as cli_main


def main() -> int:
    return cli_main(["train", *sys.argv[1:]])


if __name__ == "__main__":  # guarded: spawned worker processes re-import this module
    sys.exit(main())
