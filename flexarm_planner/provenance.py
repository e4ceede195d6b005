"""Where an artefact came from: the git commit of the code, a file's sha256, the command.

Recorded in the model file (``training``), the training report and the evaluation's
``results.json`` so that a figure can be traced to the code and data that made it.
No ROS imports.
"""
from __future__ import annotations

import hashlib
import shlex
import subprocess
from pathlib import Path

from flexarm_planner.resources import SOURCE_ROOT

__all__ = ["git_commit", "file_sha256", "command_line"]


def git_commit(root: str | Path = SOURCE_ROOT) -> str:
    """``git rev-parse HEAD`` of the checkout at ``root``, with ``-dirty`` appended when
    tracked files differ from that commit; ``"unknown"`` outside a git checkout (an
    installed package) or without git."""
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                              text=True, timeout=10)
        if head.returncode != 0:
            return "unknown"
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain",
                                "--untracked-files=no"], capture_output=True, text=True,
                               timeout=30)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")


def file_sha256(path: str | Path) -> str:
    """Hex sha256 of the file's bytes.  Raises OSError if it cannot be read."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def command_line(argv: list[str]) -> str:
    """``flexarm <argv>``, arguments quoted as a shell would need them."""
    return shlex.join(["flexarm", *argv])
