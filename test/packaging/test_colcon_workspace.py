"""A ROS 2 user's path (issue 16): the README's colcon workspace build, tested end to end.

The repository's committed HEAD is cloned into ``<tmp>/ws/src/flexarm`` as the README says, the
README's own ``colcon build`` line (read from the README, so the two cannot drift apart) is run
with the colcon pinned in requirements.txt, and the result is checked as a ROS user meets it:

- both packages built, the node executables in ``install/flexarm/lib/flexarm``, the interfaces'
  Python module, ``share/flexarm`` with package.xml, config, launch and models;
- the environment of ``source install/setup.bash`` (the README's line, really sourced in bash)
  puts the install first: modules, ament index and the interfaces' libraries;
- the launch file compiles, and its ``generate_launch_description`` names executables and
  parameter files that the install holds (parsed with ast: ``launch`` / ``launch_ros`` are not
  on PyPI, so ``ros2 launch`` itself is not run here);
- the colcon-installed planner node, started with the command line launch_ros builds from that
  description, answers a PlanTrajectory request over DDS on loopback in this run's domain.

The underlay is the PyPI-wheel ROS 2 of this venv in place of ``/opt/ros/jazzy``:
:func:`underlay_env` sets what ``source /opt/ros/jazzy/setup.bash`` would set for it.
"""
from __future__ import annotations

import ast
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path
from typing import Callable, Dict, List

import pytest
import yaml

from conftest import REPO, NodeProcess, ros_env

pytestmark = [pytest.mark.slow, pytest.mark.ros]

PREFIX = Path(sys.prefix)  # the venv: the ROS 2 wheels, the role of /opt/ros/jazzy
PY_SITE = f"lib/python{sys.version_info[0]}.{sys.version_info[1]}/site-packages"
README_SECTION = "## Using it from a full ROS 2 install"
NODE_EXECUTABLES = ("flexarm_planner_node", "flexarm_sim_node")
#: Variables a sourced ROS environment sets, and the wheels' bootstrapper guard (set in this
#: process, it would stop a child from adding the wheels' libraries): dropped from the
#: test's own environment first, as a fresh shell would not have them.
ROS_VARIABLES = ("AMENT_PREFIX_PATH", "CMAKE_PREFIX_PATH", "COLCON_PREFIX_PATH", "PYTHONPATH",
                 "LD_LIBRARY_PATH", "ROS_DISTRO", "ROS_VERSION", "ROS_PYTHON_VERSION",
                 "PKG_CONFIG_PATH", "VIRTUAL_ENV", "_ROS_WHEELS_BOOTSTRAP_COMPLETE")
GOAL = [1.0, 0.5, -1.0]
COLCON_HOME = REPO / "build" / "colcon_home_empty"


# --------------------------------------------------------------------------- the README
def readme_commands() -> List[str]:
    """The shell lines of the first code block under the README's full-ROS heading."""
    text = (REPO / "README.md").read_text()
    assert README_SECTION in text, f"README has no section {README_SECTION!r}"
    section = text.split(README_SECTION, 1)[1]
    block = re.search(r"^```[^\n]*\n(.*?)^```", section, re.S | re.M)
    assert block, f"no code block under {README_SECTION!r}"
    return [line.strip() for line in block.group(1).splitlines() if line.strip()]


def readme_line(prefix: str) -> List[str]:
    """The README command (one step of a ``&&`` chain) that starts with ``prefix``, split."""
    for line in readme_commands():
        for step in line.split("&&"):
            words = shlex.split(step)
            if words[:len(prefix.split())] == prefix.split():
                return words
    raise AssertionError(f"the README's workspace commands have no {prefix!r} line: "
                         f"{readme_commands()}")


def option_values(words: List[str], option: str) -> List[str]:
    """The values after ``option`` up to the next ``-``-option."""
    assert option in words, f"{option} missing from {words}"
    values = []
    for w in words[words.index(option) + 1:]:
        if w.startswith("-"):
            break
        values.append(w)
    return values


# --------------------------------------------------------------------------- environments
def underlay_env() -> Dict[str, str]:
    """What ``source /opt/ros/jazzy/setup.bash`` sets, for the ROS 2 wheels of this venv.

    PATH starts with the venv's bin (its python runs colcon, CMake's FindPython3 and the
    rosidl generators), AMENT_PREFIX_PATH and CMAKE_PREFIX_PATH are the venv prefix. No
    PYTHONPATH / LD_LIBRARY_PATH: the venv's interpreter has its site-packages, and the
    wheels' bootstrapper (a .pth file) re-executes each new interpreter once with their
    libraries added to LD_LIBRARY_PATH. DDS stays on loopback in this run's domain.
    """
    env = {k: v for k, v in ros_env().items()
           if k not in ROS_VARIABLES and not k.startswith("COLCON_")}
    env["PATH"] = f"{PREFIX / 'bin'}{os.pathsep}{env.get('PATH', '/usr/bin:/bin')}"
    env["AMENT_PREFIX_PATH"] = str(PREFIX)
    env["CMAKE_PREFIX_PATH"] = str(PREFIX)
    env["COLCON_HOME"] = str(COLCON_HOME)  # no user defaults.yaml / mixins change the build
    return env


def sourced_env(ws: Path, script: str) -> Dict[str, str]:
    """The environment after ``source <script>`` in bash (on top of the underlay), in ``ws``."""
    out = subprocess.run(["bash", "-c", f'source "{script}" >/dev/null && env -0'],
                         cwd=ws, env=underlay_env(), capture_output=True, check=True)
    pairs = (item.split("=", 1) for item in out.stdout.decode().split("\0") if "=" in item)
    return {k: v for k, v in pairs if not k.startswith("BASH_FUNC_") and k != "_"}


def entries(value: str) -> List[str]:
    return [p for p in value.split(os.pathsep) if p]


# --------------------------------------------------------------------------- the build
@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    """A colcon workspace with the repository cloned into src/ and built by the README's line."""
    ws = tmp_path_factory.mktemp("colcon") / "ws"
    clone = readme_line("git clone")
    assert clone[-1] == "flexarm", f"README clones into {clone[-1]!r}, the test into src/flexarm"
    src = ws / "src"
    src.mkdir(parents=True)
    subprocess.run(["git", "clone", "--quiet", str(REPO), str(src / "flexarm")], check=True)
    head = [subprocess.run(["git", "-C", str(d), "rev-parse", "HEAD"], capture_output=True,
                           text=True, check=True).stdout for d in (REPO, src / "flexarm")]
    assert head[0] == head[1], head
    COLCON_HOME.mkdir(parents=True, exist_ok=True)
    # The wheels' exported CMake targets name the wheel builder's include folders (make venv
    # rewrites them already; idempotent).
    subprocess.run([sys.executable, str(REPO / "tools" / "build_interfaces.py"), "--patch-only"],
                   check=True)
    build = readme_line("colcon build")
    colcon = PREFIX / "bin" / "colcon"
    assert colcon.is_file(), f"{colcon} missing: colcon-common-extensions is pinned in " \
                             "requirements.txt, run `make venv`"
    result = subprocess.run(build, cwd=ws, env=underlay_env(), capture_output=True, text=True)
    assert result.returncode == 0, (f"{shlex.join(build)} failed ({result.returncode}):\n"
                                    f"{result.stdout[-4000:]}\n{result.stderr[-4000:]}")
    return {"ws": ws, "install": ws / "install", "output": result.stdout}


def test_readme_build_command_builds_both_packages(workspace):
    out = workspace["output"]
    assert "Summary: 2 packages finished" in out, out
    for pkg in ("flexarm_interfaces", "flexarm"):
        assert f"Finished <<< {pkg}" in out, out
    install = workspace["install"]
    lib = install / "flexarm" / "lib" / "flexarm"
    for exe in NODE_EXECUTABLES:
        assert (lib / exe).is_file() and os.access(lib / exe, os.X_OK), sorted(os.listdir(lib))
    iface = install / "flexarm_interfaces" / PY_SITE / "flexarm_interfaces"
    for module in ("srv/_plan_trajectory.py", "msg/_vibration_state.py", "msg/_motion_summary.py"):
        assert (iface / module).is_file(), f"{iface / module} missing"
    assert list(iface.glob("flexarm_interfaces_s__rosidl_typesupport_*.so")), sorted(os.listdir(iface))
    share = install / "flexarm" / "share" / "flexarm"
    assert (share / "package.xml").read_text() == (REPO / "package.xml").read_text()
    for folder in ("config", "launch", "models"):
        shipped = sorted(p.name for p in (REPO / folder).iterdir() if p.is_file())
        assert shipped and sorted(os.listdir(share / folder)) == shipped, folder
    assert (install / "flexarm_interfaces" / "share" / "ament_index" / "resource_index"
            / "packages" / "flexarm_interfaces").is_file()


def test_plain_clone_needs_the_readme_paths(workspace):
    """Why the README names two paths: colcon and rosdep stop crawling at the root package."""
    from catkin_pkg.packages import find_packages

    ws = workspace["ws"]

    def colcon_list(*args: str) -> List[str]:
        out = subprocess.run([str(PREFIX / "bin" / "colcon"), "--log-base", os.devnull, "list",
                              "--names-only", *args], cwd=ws, env=underlay_env(),
                             capture_output=True, text=True, check=True)
        return sorted(out.stdout.split())

    assert colcon_list() == ["flexarm"]  # a plain clone: the nested package is not seen
    build = readme_line("colcon build")
    assert colcon_list("--base-paths", *option_values(build, "--base-paths")) == \
        ["flexarm", "flexarm_interfaces"]
    # rosdep --from-paths reads each path with catkin_pkg.packages.find_packages.
    rosdep = readme_line("rosdep install")
    assert "--ignore-src" in rosdep
    found = [p.name for path in option_values(rosdep, "--from-paths")
             for p in find_packages(str(ws / path)).values()]
    assert sorted(found) == ["flexarm", "flexarm_interfaces"]
    assert [p.name for p in find_packages(str(ws / "src")).values()] == ["flexarm"]


def test_setup_bash_puts_the_install_first(workspace):
    ws, install = workspace["ws"], workspace["install"]
    env = sourced_env(ws, readme_line("source")[-1])
    assert entries(env["AMENT_PREFIX_PATH"])[:2] == [str(install / "flexarm"),
                                                    str(install / "flexarm_interfaces")]
    assert str(PREFIX) in entries(env["AMENT_PREFIX_PATH"])
    assert str(install / "flexarm_interfaces" / "lib") in entries(env["LD_LIBRARY_PATH"])
    assert set(entries(env["PYTHONPATH"])) >= {str(install / "flexarm" / PY_SITE),
                                               str(install / "flexarm_interfaces" / PY_SITE)}
    # The node executables' interpreter imports everything from the install, not from the
    # checkout this test runs in (which the venv also has, editable).
    python = (install / "flexarm" / "lib" / "flexarm" / NODE_EXECUTABLES[0]).read_text() \
        .splitlines()[0].removeprefix("#!").strip()
    # Loading the type support maps the interfaces' typesupport extension into the process.
    probe = ("import flexarm_planner, flexarm_sim, rclpy, flexarm_interfaces.srv as s;"
             "from rclpy.type_support import check_for_type_support;"
             "from ament_index_python.packages import get_package_share_directory as g;"
             "check_for_type_support(s.PlanTrajectory);"
             "ext = sorted({l.split()[-1] for l in open('/proc/self/maps')"
             "              if 'flexarm_interfaces_s__rosidl_typesupport_c' in l});"
             "print(flexarm_planner.__file__, flexarm_sim.__file__, s.__file__, g('flexarm'), *ext)")
    out = subprocess.run([python, "-c", probe], env=env, cwd=ws, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    planner, sim, srv, share, *ext = out.stdout.split()
    assert planner.startswith(str(install / "flexarm" / PY_SITE)), planner
    assert sim.startswith(str(install / "flexarm" / PY_SITE)), sim
    assert srv.startswith(str(install / "flexarm_interfaces" / PY_SITE)), srv
    assert share == str(install / "flexarm" / "share" / "flexarm")
    assert ext and all(e.startswith(str(install / "flexarm_interfaces" / PY_SITE)) for e in ext), ext


# --------------------------------------------------------------------------- the launch file
class LaunchParseError(AssertionError):
    """The launch file uses a construct this test does not evaluate: extend launch_nodes()."""


def launch_nodes(path: Path, share_of: Callable[[str], str]) -> List[dict]:
    """The Node actions of ``generate_launch_description()`` as keyword dicts, evaluated.

    A small evaluator of the function body: assignments, string constants, names, lists,
    dicts, ``os.path.join`` and ``get_package_share_directory`` (``share_of``), and the
    returned ``LaunchDescription([Node(...), ...])``. Anything else raises LaunchParseError.
    """
    source = path.read_text()
    compile(source, str(path), "exec")
    tree = ast.parse(source)
    imports = {(n.module, a.name) for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)
               for a in n.names}
    assert ("launch", "LaunchDescription") in imports and ("launch_ros.actions", "Node") in imports
    funcs = [n for n in tree.body if isinstance(n, ast.FunctionDef)
             and n.name == "generate_launch_description"]
    assert len(funcs) == 1, "no generate_launch_description()"
    scope: Dict[str, object] = {}

    def call_name(node: ast.Call) -> str:
        return ast.unparse(node.func)

    def ev(node: ast.AST):
        if isinstance(node, ast.Constant):
            return node.value
        if isinstance(node, ast.Name) and node.id in scope:
            return scope[node.id]
        if isinstance(node, ast.List):
            return [ev(e) for e in node.elts]
        if isinstance(node, ast.Dict):
            return {ev(k): ev(v) for k, v in zip(node.keys, node.values)}
        if isinstance(node, ast.Call) and not node.keywords and call_name(node) == "os.path.join":
            return os.path.join(*(ev(a) for a in node.args))
        if isinstance(node, ast.Call) and call_name(node) == "get_package_share_directory":
            return share_of(ev(node.args[0]))
        if isinstance(node, ast.Call) and call_name(node) == "Node" and not node.args:
            return {"Node": {k.arg: ev(k.value) for k in node.keywords}}
        if isinstance(node, ast.Call) and call_name(node) == "LaunchDescription":
            return {"LaunchDescription": [ev(a) for a in node.args]}
        raise LaunchParseError(f"{path}:{getattr(node, 'lineno', '?')}: cannot evaluate "
                               f"{ast.unparse(node)!r}")

    result = None
    for stmt in funcs[0].body:
        if isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant):
            continue  # docstring
        if isinstance(stmt, ast.Assign) and len(stmt.targets) == 1 \
                and isinstance(stmt.targets[0], ast.Name):
            scope[stmt.targets[0].id] = ev(stmt.value)
        elif isinstance(stmt, ast.Return):
            result = ev(stmt.value)
        else:
            raise LaunchParseError(f"{path}:{stmt.lineno}: cannot evaluate {ast.unparse(stmt)!r}")
    assert isinstance(result, dict) and "LaunchDescription" in result, result
    (actions,) = result["LaunchDescription"]
    assert all(isinstance(a, dict) and "Node" in a for a in actions), actions
    return [a["Node"] for a in actions]


def node_command(install: Path, node: dict, tmp: Path) -> List[str]:
    """The command line launch_ros runs for a Node action (launch_ros.actions.Node, Jazzy).

    The executable from ``<prefix of package>/lib/<package>``; ``--ros-args``, the node name
    and namespace as ``-r __node:=`` / ``-r __ns:=``, then each ``parameters`` entry in order:
    a file as ``--params-file``, a dict written to a temporary parameters file first, keyed
    by the node's full name (as ``Node._create_params_file_from_dict`` does for a node whose
    name and namespace are given).
    """
    exe = install / node["package"] / "lib" / node["package"] / node["executable"]
    namespace = "/" + node["namespace"].strip("/")
    cmd = [str(exe), "--ros-args", "-r", f"__node:={node['name']}", "-r", f"__ns:={namespace}"]
    for i, entry in enumerate(node.get("parameters", [])):
        if isinstance(entry, dict):
            path = tmp / f"launch_params_{node['name']}_{i}.yaml"
            path.write_text(yaml.safe_dump(
                {f"{namespace}/{node['name']}": {"ros__parameters": entry}}))
            entry = str(path)
        cmd += ["--params-file", entry]
    return cmd


@pytest.fixture(scope="module")
def launched(workspace):
    """The installed launch file's Node actions by executable, as resolved in the sourced env."""
    from ament_index_python.packages import get_package_share_directory

    install = workspace["install"]
    ament_path = sourced_env(workspace["ws"], readme_line("source")[-1])["AMENT_PREFIX_PATH"]

    def share_of(package: str) -> str:  # the real lookup, on the sourced AMENT_PREFIX_PATH
        saved = os.environ.get("AMENT_PREFIX_PATH")
        os.environ["AMENT_PREFIX_PATH"] = ament_path
        try:
            return get_package_share_directory(package)
        finally:
            if saved is None:
                os.environ.pop("AMENT_PREFIX_PATH", None)
            else:
                os.environ["AMENT_PREFIX_PATH"] = saved

    nodes = launch_nodes(install / "flexarm" / "share" / "flexarm" / "launch" / "flexarm.launch.py",
                         share_of)
    return {n["executable"]: n for n in nodes}


def test_launch_file_refers_to_the_installed_nodes_and_parameter_files(workspace, launched):
    install = workspace["install"]
    assert sorted(launched) == sorted(NODE_EXECUTABLES)
    config = install / "flexarm" / "share" / "flexarm" / "config"
    for exe, name in zip(NODE_EXECUTABLES, ("planner", "sim")):
        node = launched[exe]
        assert node["package"] == "flexarm"
        assert (name, node["namespace"]) == (node["name"], "flexarm")
        assert (install / "flexarm" / "lib" / "flexarm" / exe).is_file()
        params = node["parameters"]
        files = [p for p in params if isinstance(p, str)]
        assert files == [str(config / f"{name}.yaml")], params
        assert [p for p in params if isinstance(p, dict)] == [{"arm_file": str(config / "arm.yaml")}]
        for f in files + [str(config / "arm.yaml")]:
            data = yaml.safe_load(Path(f).read_text())
            assert "ros__parameters" in data["/**"], f


# --------------------------------------------------------------------------- a plan over DDS
def ask_planner(node_name: str, parameters: List[str], timeout: float = 60.0):
    """From a client in this process: the node's ``parameters`` (GetParameters) and one qc plan
    (PlanTrajectory ``<namespace>/plan_trajectory``); (parameter values, plan response)."""
    import rclpy
    from rcl_interfaces.srv import GetParameters
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    from flexarm_interfaces.srv import PlanTrajectory

    namespace = node_name.rsplit("/", 1)[0]
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node("colcon_workspace_client", context=ctx)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)

        def call(srv_type, name, request):
            client = node.create_client(srv_type, name)
            assert client.wait_for_service(timeout_sec=timeout), f"no {name} within {timeout} s"
            future = client.call_async(request)
            executor.spin_until_future_complete(future, timeout_sec=timeout)
            assert future.done(), f"no answer from {name} within {timeout} s"
            return future.result()

        got = call(GetParameters, f"{node_name}/get_parameters",
                   GetParameters.Request(names=parameters))
        values = dict(zip(parameters, (v.string_value for v in got.values)))
        req = PlanTrajectory.Request()
        req.start.positions = [0.0, 0.0, 0.0]
        req.goal.positions = list(GOAL)
        req.duration = 1.0
        req.method = "qc"
        return values, call(PlanTrajectory, f"{namespace}/plan_trajectory", req)
    finally:
        rclpy.shutdown(context=ctx)


def share_precompiled_kernels(install: Path) -> List[Path]:
    """Copy this venv's ahead-of-time kernels (``online_kernels.*``, if built) beside the
    installed ``physics/precompiled.py`` (its ``__pycache__``); the files copied."""
    built = sorted((REPO / "flexarm_planner" / "physics" / "__pycache__").glob("online_kernels*"))
    targets = [p.parent for p in install.rglob("flexarm_planner/physics/precompiled.py")]
    assert targets, f"no flexarm_planner/physics/precompiled.py under {install}"
    copied = []
    for folder in targets:
        (folder / "__pycache__").mkdir(exist_ok=True)
        for src in built:
            dst = folder / "__pycache__" / src.name
            dst.write_bytes(src.read_bytes())
            copied.append(dst)
    return copied


def test_installed_planner_node_plans_over_dds(workspace, launched, tmp_path):
    ws, install = workspace["ws"], workspace["install"]
    env = sourced_env(ws, readme_line("source")[-1])
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert env["ROS_DOMAIN_ID"] == ros_env()["ROS_DOMAIN_ID"]
    # The install has no compiled kernels (numba's cache and the ahead-of-time extension live
    # beside each source file), so its first plan would spend most of this test in numba's
    # JIT. It gets this venv's extension instead: the same sources, numba and CPU, which the
    # loader's own manifest check decides (physics/precompiled.py), as `make venv` would give
    # it. warm_up false: the one qc request below loads only what it needs.
    share_precompiled_kernels(install)
    cmd = node_command(install, launched["flexarm_planner_node"], tmp_path) + ["-p",
        "warm_up:=false"]
    node = NodeProcess(cmd, env=env, cwd=tmp_path, interpreter=None)  # through its shebang
    try:
        ready = node.wait_for_line("planner ready", timeout=180)
        share = install / "flexarm" / "share" / "flexarm"
        assert f"model {share / 'models' / 'default.npz'}" in ready, ready
        assert "/flexarm/plan_trajectory" in ready, ready
        params, resp = ask_planner("/flexarm/planner", ["arm_file"], timeout=120.0)
    finally:
        node.stop()
    # The node runs on the installed arm file the launch file passes (also its installed
    # default: these parameter values equal the node's defaults, so this shows the files load,
    # not which one set the value).
    assert params == {"arm_file": str(share / "config" / "arm.yaml")}, params
    assert resp.success, resp.message
    assert resp.method == "qc" and resp.candidate == "qc"
    # the installed interface is this source tree's: the outcome and candidate fields too
    assert resp.outcome == resp.OUTCOME_PLANNED and resp.candidate_source == "qc"
    traj = resp.trajectory
    assert list(traj.joint_names) == ["joint1", "joint2", "joint3"]
    assert len(traj.points) >= 2
    assert list(traj.points[0].positions) == [0.0, 0.0, 0.0]
    assert list(traj.points[-1].positions) == pytest.approx(GOAL, abs=1e-12)
    end = traj.points[-1].time_from_start
    assert end.sec + end.nanosec * 1e-9 == pytest.approx(1.0)
    assert resp.objective == resp.objective_qc > 0.0
