#!/usr/bin/env python3
"""Build flexarm_interfaces with plain CMake and install it into the running venv.

Recipe (shared/ros2-from-pypi.md): the ROS 2 wheels' exported CMake targets name the
wheel builder's Python and numpy include folders, which do not exist here; rewrite them to
this interpreter's before configuring, then cmake configure/build/install into sys.prefix.
Run with the venv's python:  .venv/bin/python tools/build_interfaces.py
With --patch-only it only rewrites the include paths (idempotent): what a colcon workspace
built against this venv's ROS wheels needs (test/test_colcon_workspace.py, README).
"""
import glob
import os
import re
import subprocess
import sys
import sysconfig
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PKG = os.path.join(ROOT, "flexarm_interfaces")
BUILD = os.path.join(ROOT, "build", "flexarm_interfaces")


def patch_exports(prefix):
    """Point foreign Python/numpy include dirs in *Export.cmake at this interpreter's."""
    import numpy

    py_inc = sysconfig.get_paths()["include"]
    np_inc = numpy.get_include()
    # Any absolute path ending in include/python3.X or numpy/(_)core/include that is not ours.
    py_re = re.compile(r'[^";]*/include/python3\.\d+')
    np_re = re.compile(r'[^";]*/numpy/_?core/include')
    changed = 0
    for path in glob.glob(os.path.join(prefix, "share", "*", "cmake", "*Export.cmake")):
        with open(path) as f:
            text = f.read()
        new = np_re.sub(lambda m: np_inc if not os.path.isdir(m.group(0)) else m.group(0), text)
        new = py_re.sub(lambda m: py_inc if not os.path.isdir(m.group(0)) else m.group(0), new)
        if new != text:
            with open(path, "w") as f:
                f.write(new)
            changed += 1
    return changed


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    unknown = [a for a in argv if a != "--patch-only"]
    if unknown:
        sys.stderr.write(f"usage: build_interfaces.py [--patch-only]; unknown arguments {unknown}\n")
        return 2
    prefix = sys.prefix
    t0 = time.time()
    n = patch_exports(prefix)
    if n:
        print(f"[build_interfaces] rewrote include paths in {n} Export.cmake files", flush=True)
    if "--patch-only" in argv:
        return 0
    os.makedirs(BUILD, exist_ok=True)
    env = dict(os.environ)
    # Build tools (rosidl generators) are run through this venv's python.
    env["PATH"] = os.path.join(prefix, "bin") + os.pathsep + env.get("PATH", "")
    env.setdefault("AMENT_PREFIX_PATH", prefix)
    jobs = str(os.cpu_count() or 2)
    cmds = [
        ["cmake", "-S", PKG, "-B", BUILD,
         f"-DCMAKE_INSTALL_PREFIX={prefix}", f"-DCMAKE_PREFIX_PATH={prefix}",
         f"-DPython3_EXECUTABLE={sys.executable}", "-DBUILD_TESTING=OFF",
         "-DCMAKE_BUILD_TYPE=Release"],
        ["cmake", "--build", BUILD, "-j", jobs],
        ["cmake", "--install", BUILD],
    ]
    log_path = os.path.join(BUILD, "build.log")
    with open(log_path, "w") as log:
        for cmd in cmds:
            r = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, env=env)
            if r.returncode != 0:
                log.flush()
                with open(log_path) as f:
                    sys.stderr.write(f.read()[-6000:])
                sys.stderr.write(f"\n[build_interfaces] FAILED: {' '.join(cmd)} (log: {log_path})\n")
                return r.returncode
    # Smoke check in a fresh interpreter (the wheels' bootstrapper sets LD_LIBRARY_PATH there).
    r = subprocess.run([sys.executable, "-c",
                        "from flexarm_interfaces.srv import PlanTrajectory;"
                        "from flexarm_interfaces.msg import VibrationState, MotionSummary;"
                        "PlanTrajectory.Request(); VibrationState(); MotionSummary()"])
    if r.returncode != 0:
        sys.stderr.write("[build_interfaces] installed, but flexarm_interfaces does not import\n")
        return 1
    print(f"[build_interfaces] flexarm_interfaces built and installed into {prefix} "
          f"in {time.time() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
