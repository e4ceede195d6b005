"""Shared test setup: DDS isolation for every test run, helpers to start ROS nodes.

Every test run gets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (no DDS traffic off loopback) and
a ROS_DOMAIN_ID (the one set, else its own), written into os.environ so that every subprocess
inherits them; the nodes it starts live in a namespace of their own (RUN_NAMESPACE).

With CI set, a required dependency that does not import fails the run instead of skipping.
"""
from __future__ import annotations

import os
import secrets
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Dict, List, Optional, Sequence

import pytest

REPO = Path(__file__).resolve().parents[1]
TEST_DIR = Path(__file__).resolve().parent
IN_CI = bool(os.environ.get("CI"))


def _pick_domain_id() -> int:
    """Domain id for this run: FLEXARM_TEST_DOMAIN_ID if set, else ROS_DOMAIN_ID if set (the
    Makefile exports one per `make` run), else drawn at random for this run in 1..101 (never
    0, the default domain; 101 keeps Fast DDS's ports below 65535 with many participants)."""
    for name in ("FLEXARM_TEST_DOMAIN_ID", "ROS_DOMAIN_ID"):
        value = os.environ.get(name, "").strip()
        if value:
            try:
                domain = int(value)
            except ValueError:
                raise pytest.UsageError(f"{name}={value!r} is not an integer domain id") from None
            if not 0 <= domain <= 232:
                raise pytest.UsageError(f"{name}={domain} is outside the ROS domain ids 0..232")
            return domain
    return 1 + secrets.randbelow(101)


DOMAIN_ID = _pick_domain_id()
#: Namespace of the nodes this run starts: unique per run, so that two runs that meet in one
#: domain (the same ROS_DOMAIN_ID, or two random draws alike) never call each other's services.
RUN_NAMESPACE = f"/flexarm_test_{os.getpid()}_{secrets.token_hex(3)}"
_ROS_ENV = {
    "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
    "ROS_DOMAIN_ID": str(DOMAIN_ID),
}
# Set at import time too, so that even collection-time imports of rclpy see it.
os.environ.update(_ROS_ENV)
os.environ.pop("ROS_STATIC_PEERS", None)


def ros_env(extra: Optional[Dict[str, str]] = None) -> Dict[str, str]:
    """A full environment for a child process: os.environ plus this run's DDS settings."""
    env = dict(os.environ)
    env.update(_ROS_ENV)
    env.setdefault("PYTHONUNBUFFERED", "1")
    if extra:
        env.update(extra)
    return env


def _rclpy_available() -> Optional[str]:
    try:
        import rclpy  # noqa: F401
        return None
    except Exception as e:  # ImportError or a broken native library
        return f"{type(e).__name__}: {e}"


_RCLPY_ERROR = _rclpy_available()


#: Modules every test needs (requirements.txt and the interfaces `make venv` builds); with CI
#: set, one that does not import fails the run before any test.
REQUIRED_MODULES = ("rclpy", "trajectory_msgs.msg", "sensor_msgs.msg", "std_srvs.srv",
                    "visualization_msgs.msg", "flexarm_interfaces.srv", "flexarm_interfaces.msg",
                    "distributed", "torch", "numba", "scipy", "matplotlib", "yaml")


def _missing_modules() -> list[str]:
    import importlib

    missing = []
    for name in REQUIRED_MODULES:
        try:
            importlib.import_module(name)
        except Exception as e:  # ImportError or a broken native library
            missing.append(f"{name} ({type(e).__name__}: {e})")
    return missing


def pytest_configure(config):
    if IN_CI:
        missing = _missing_modules()
        if missing:
            raise pytest.UsageError(
                "CI is set but required modules do not import: " + "; ".join(missing)
                + ". No test may be skipped in CI. Run `make venv` (tools/setup_env.sh).")


def pytest_collection_modifyitems(config, items):
    if not _RCLPY_ERROR:
        return
    skip = pytest.mark.skip(reason=f"rclpy unavailable: {_RCLPY_ERROR} (never skipped in CI)")
    for item in items:
        if "ros" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(scope="session", autouse=True)
def ros_isolation():
    """Session-wide DDS isolation (LOCALHOST discovery, per-run domain id) in os.environ."""
    saved = {k: os.environ.get(k) for k in _ROS_ENV}
    os.environ.update(_ROS_ENV)
    yield dict(_ROS_ENV)
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


@pytest.fixture
def ros_environ() -> Dict[str, str]:
    """Fixture form of ros_env()."""
    return ros_env()


class NodeProcess:
    """A child process (usually a ROS node) whose output is collected in a thread.

    ``args`` go to this interpreter (``python args...``); with ``interpreter=None`` they are
    the whole command line (e.g. an installed node executable run through its shebang).
    """

    def __init__(self, args: Sequence[str], env: Optional[Dict[str, str]] = None,
                 cwd: Optional[os.PathLike] = None, interpreter: Optional[str] = sys.executable):
        self.args = list(args)
        self.lines: List[str] = []
        self._cond = threading.Condition()
        command = [interpreter, *self.args] if interpreter else self.args
        self.proc = subprocess.Popen(
            command, env=env or ros_env(), cwd=str(cwd or REPO),
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True, bufsize=1)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self._cond:
                self.lines.append(line.rstrip("\n"))
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    @property
    def output(self) -> str:
        with self._cond:
            return "\n".join(self.lines)

    def wait_for_line(self, needle: str, timeout: float = 30.0) -> str:
        """Block until a line containing ``needle`` is printed; fail if the process dies first."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                for line in self.lines:
                    if needle in line:
                        return line
                if self.proc.poll() is not None and not self._reader.is_alive():
                    raise RuntimeError(f"process {self.args} exited with {self.proc.returncode} "
                                       f"before printing {needle!r}:\n{self.output_unlocked()}")
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"no {needle!r} from {self.args} within {timeout} s:\n"
                                       f"{self.output_unlocked()}")
                self._cond.wait(min(left, 0.2))

    def output_unlocked(self) -> str:
        return "\n".join(self.lines)

    def stop(self, timeout: float = 5.0) -> int:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout)
        self._reader.join(timeout)
        return self.proc.returncode


def start_node(script: os.PathLike | str, *args: str, ready: str = "READY",
               timeout: float = 30.0, env: Optional[Dict[str, str]] = None) -> NodeProcess:
    """Start ``python script args...`` with ros_env() and wait for a line containing ``ready``."""
    node = NodeProcess([str(script), *args], env=env)
    try:
        node.wait_for_line(ready, timeout)
    except Exception:
        node.stop()
        raise
    return node


@pytest.fixture
def node_starter():
    """Fixture: start(script, *args, ready=..., timeout=...) -> NodeProcess; stopped afterwards."""
    started: List[NodeProcess] = []

    def start(script, *args, **kw) -> NodeProcess:
        node = start_node(script, *args, **kw)
        started.append(node)
        return node

    yield start
    for node in reversed(started):
        node.stop()
