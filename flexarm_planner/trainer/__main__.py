"""``python -m flexarm_planner.trainer ARGS`` == ``flexarm train ARGS``."""
import sys


def main() -> int:
    from flexarm_planner.cli import main as cli_main

    return cli_main(["train", *sys.argv[1:]])


if __name__ == "__main__":  # guarded: spawned worker processes re-import this module
    sys.exit(main())
