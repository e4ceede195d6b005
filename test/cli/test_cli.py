"""The flexarm command line: help for everything, lazy imports, exit codes."""
import os
import re
import shutil
import subprocess
import sys

import pytest

from flexarm_planner import cli

SUBCOMMANDS = ["plan", "planner", "sim", "up", "demo", "train", "evaluate"]


def _run(*args):
    return subprocess.run([sys.executable, "-m", "flexarm_planner.cli", *args],
                          capture_output=True, text=True, timeout=120)


def test_registry_lists_all_subcommands():
    assert set(SUBCOMMANDS) <= set(cli.SUBCOMMANDS)


def test_top_level_help():
    r = _run("--help")
    assert r.returncode == 0, r.stderr
    for name in SUBCOMMANDS:
        assert name in r.stdout


@pytest.mark.parametrize("name", SUBCOMMANDS)
def test_subcommand_help(name):
    r = _run(name, "--help")
    assert r.returncode == 0, r.stderr
    assert f"flexarm {name}" in r.stdout


def test_console_script_installed():
    exe = shutil.which("flexarm", path=os.path.dirname(sys.executable) + os.pathsep
                       + os.environ.get("PATH", ""))
    assert exe, "console script `flexarm` is not installed (pip install -e .)"
    r = subprocess.run([exe, "--help"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr


def test_help_does_not_import_heavy_modules():
    code = ("import sys\n"
            "from flexarm_planner import cli\n"
            "try:\n    cli.main(['--help'])\nexcept SystemExit:\n    pass\n"
            "heavy = [m for m in ('rclpy', 'torch', 'numba', 'scipy') if m in sys.modules]\n"
            "print('HEAVY', heavy)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert "HEAVY []" in r.stdout, r.stdout + r.stderr


def test_a_command_no_installed_package_provides_exits_2(monkeypatch, capsys):
    """An entry-point subcommand (``flexarm sim`` is the simulator package's) without a
    package that registers it: a message, exit 2, no traceback."""
    monkeypatch.setitem(cli.SUBCOMMANDS, "sim", cli.Subcommand("x", "entry-point:no_such_cmd"))
    assert cli.main(["sim"]) == 2
    err = capsys.readouterr().err
    assert ("flexarm sim: no installed package provides this command (entry point "
            "'no_such_cmd' of the group 'flexarm.subcommands')") in err
    assert "Traceback" not in err


def test_no_command_exits_2():
    assert cli.main([]) == 2


def test_registered_module_is_used(tmp_path, monkeypatch):
    mod = tmp_path / "flexarm_fake_cmd.py"
    mod.write_text("def add_arguments(p):\n    p.add_argument('--x', type=int, default=1)\n"
                   "def run(args):\n    return args.x + 10\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setitem(cli.SUBCOMMANDS, "plan", cli.Subcommand("x", "flexarm_fake_cmd"))
    assert cli.main(["plan", "--x", "5"]) == 15


def test_ctrl_c_exits_130(tmp_path, monkeypatch, capsys):
    mod = tmp_path / "flexarm_fake_int.py"
    mod.write_text("def run(args):\n    raise KeyboardInterrupt\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setitem(cli.SUBCOMMANDS, "sim", cli.Subcommand("x", "flexarm_fake_int"))
    assert cli.main(["sim"]) == 130
    assert "Traceback" not in capsys.readouterr().err


@pytest.mark.parametrize("seed, match", [
    ("2020", r"--seed 2020 is a development set's seed \(DEVELOPMENT_SEEDS 7, 11, 2020"),
    ("1530906949", "--seed 1530906949 is a development set's seed"),
    ("1369984144", r"--seed 1369984144 is the final evaluation set's seed \(FINAL_SEED\)"),
    (str(2 ** 32), r"--seed must be in \[0, 2\^32\), got 4294967296"),
    ("-1", r"--seed must be in \[0, 2\^32\), got -1"),
])
@pytest.mark.parametrize("action", ["general", "database"])
def test_a_trainer_refuses_an_evaluation_seed(tmp_path, capsys, seed, match, action):
    out = ["--model", str(tmp_path / "m.npz")] if action == "general" else [
        "--db", str(tmp_path / "db.sqlite")]
    assert cli.main(["train", action, "--seed", seed, *out]) == 2
    assert re.search(match, capsys.readouterr().err)
    assert not list(tmp_path.iterdir())  # refused before anything is written
