"""``python -m flexarm_planner.cli ARGS`` == ``flexarm ARGS``."""
import sys

from flexarm_planner.cli import main

if __name__ == "__main__":
    sys.exit(main())
