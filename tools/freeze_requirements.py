#!/usr/bin/env python3
"""Write requirements.txt from what pip installed in the running venv (exact == pins).

Run:  .venv/bin/python tools/freeze_requirements.py  (after adding a package with pip).
Skips: the project itself (editable), distributions without a pip RECORD (the ROS wheels ship
extra egg-info metadata such as `rclpy 7.1.5` or `std_msgs` that are not PyPI packages),
pip itself. Keeps a few extras and local-version fixes (torch CPU build on disk).
"""
import importlib.metadata as md
import os
import re

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SKIP = {"flexarm", "pip"}
EXTRAS = {"ros-jazzy-rclpy": "[fastrtps]", "dask": "[distributed]"}

HEADER = """\
# Pinned environment of flexarm (Python 3.11). Installed by tools/setup_env.sh (make venv).
# Regenerate with: .venv/bin/python tools/freeze_requirements.py
# torch==2.13.0 is the CPU build on this machine's disk (/opt/wheels); do not unpin it
# (a newer or unpinned torch pulls a multi-GB CUDA build).
# colcon-common-extensions (and what it pulls in: colcon-*, pytest-cov/-repeat/-rerunfailures,
# setuptools<80 from colcon-core) runs the README's workspace build in test/test_colcon_workspace.py.
"""


def norm(name):
    return re.sub(r"[-_.]+", "-", name).lower()


def main():
    pins = {}
    for d in md.distributions():
        name = d.metadata["Name"]
        if not name or norm(name) in SKIP:
            continue
        if d.read_text("RECORD") is None:  # metadata-only egg-info inside another wheel
            continue
        if d.read_text("direct_url.json") and "editable" in (d.read_text("direct_url.json") or ""):
            continue
        version = d.version.split("+")[0]  # torch 2.13.0+cpu -> 2.13.0
        pins[norm(name)] = f"{norm(name)}{EXTRAS.get(norm(name), '')}=={version}"
    path = os.path.join(ROOT, "requirements.txt")
    with open(path, "w") as f:
        f.write(HEADER)
        for key in sorted(pins):
            f.write(pins[key] + "\n")
    print(f"wrote {len(pins)} pins to {path}")


if __name__ == "__main__":
    main()
