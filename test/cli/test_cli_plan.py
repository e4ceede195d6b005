"""`flexarm plan`: --local --json output, refused requests, the service path."""
import json
import subprocess
import sys

import pytest

from conftest import RUN_NAMESPACE, ros_env, start_node
from support.ros_helpers import GOAL, cli

#: the candidate's fields (Candidate.fields, the service's fields of the same names)
CANDIDATE_FIELDS = ("candidate_source", "candidate_head", "candidate_exemplar",
                    "candidate_scale", "refinement_steps")
KEYS = {"joint_names", "points", "objective", "objective_qc", "method", "planning_time",
        "warnings", "candidate", "fallback", "allowed_planning_time", "deadline_reached",
        "negligible_vibration", "outcome", *CANDIDATE_FIELDS}


def _same_plan(d: dict, expected) -> None:
    """The JSON document ``d`` has the outcome, the candidate (its fields) and J of the
    PlanResult ``expected``."""
    assert d["outcome"] == expected.outcome.name
    assert {k: d[k] for k in CANDIDATE_FIELDS} == expected.candidate.fields()
    assert d["candidate"] == str(expected.candidate) and d["objective"] == expected.objective


def _plan(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "flexarm_planner.cli", "plan", *args],
                          capture_output=True, text=True, timeout=timeout, env=ros_env())


def test_local_json_keys():
    r = _plan("--local", "--json", "--method", "qc", "--goal", *map(str, GOAL))
    assert r.returncode == 0, r.stderr
    lines = [l for l in r.stdout.splitlines() if l.strip()]
    assert len(lines) == 1
    d = json.loads(lines[0])
    assert set(d) == KEYS
    assert d["method"] == "qc" and d["objective"] == d["objective_qc"] > 0
    assert d["outcome"] == "PLANNED" and d["candidate_source"] == "qc"
    assert d["points"][-1]["positions"] == GOAL
    assert "rclpy" not in r.stderr


def test_local_does_not_import_rclpy():
    code = ("import sys\nfrom flexarm_planner import cli\n"
            "rc = cli.main(['plan', '--local', '--json', '--method', 'qc', '--goal', '1', '0', '0'])\n"
            "print('RCLPY', 'rclpy' in sys.modules, rc, file=sys.stderr)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert "RCLPY False 0" in r.stderr, r.stderr


def test_local_fastest_calm_move_prints_the_chosen_duration_and_residual():
    from flexarm_planner.physics.arm import default_arm
    from flexarm_planner.planning.calm import fastest_calm_move
    from flexarm_planner.planning.planner import Planner

    args = ("--local", "--method", "qc", "--goal", *map(str, GOAL), "--duration", "0",
            "--residual-tolerance", "0.1")
    expected = fastest_calm_move(Planner(default_arm()), [0.0, 0.0, 0.0], GOAL, "qc", 0.1)
    r = _plan(*args)
    assert r.returncode == 0, r.stderr
    first = r.stdout.splitlines()[0]
    assert first == (f"fastest calm move: duration {expected.duration:.3f} s, predicted residual "
                     f"end-effector amplitude {expected.residual:.4g} m (tolerance 0.1 m)")
    j = _plan(*args, "--json")
    d = json.loads(j.stdout)
    assert set(d) == KEYS | {"duration", "residual_amplitude", "residual_tolerance"}
    assert (d["duration"], d["residual_amplitude"], d["residual_tolerance"]) == (
        expected.duration, expected.residual, 0.1)
    assert d["points"][-1]["time_from_start"] == pytest.approx(expected.duration, abs=1e-9)


@pytest.mark.parametrize("args, status, message", [
    (["--method", "qc", "--goal", "1.0", "0.5", "3.0"], 3,
     "goal position of joint 3 (joint3) = 3 rad is outside"),
    (["--method", "qc", "--goal", "1.0", "0.5"], 3, "goal: expected 3 joints, got 2"),
    (["--method", "qc", "--goal", "1.0", "0.5", "-1.0", "--duration", "-1"], 3,
     "duration must be positive, got -1 s"),
    (["--method", "qc", "--goal", "1.0", "0.5", "-1.0", "--duration", "0",
      "--residual-tolerance", "-0.1"], 3, "residual_tolerance must be positive, got -0.1 m"),
    (["--method", "qc", "--goal", "1.0", "0.5", "-1.0", "--residual-tolerance", "0.1"], 3,
     "residual_tolerance (0.1 m) applies only to the fastest calm move (duration 0)"),
    (["--method", "qc", "--goal", "1.0", "0.5", "-1.0", "--seed", "-1"], 3,
     "seed must be a non-negative integer"),
    (["--method", "bpnn", "--model", "none.npz", "--goal", "1.0", "0.5", "-1.0"], 7,
     "model file not found: none.npz"),
    (["--method", "qc", "--arm", "no_arm.yaml", "--goal", "1.0", "0.5", "-1.0"], 7, "no_arm.yaml"),
    (["--method", "pso", "--goal", "1.0", "0.5", "-1.0", "--allowed-planning-time", "-1"], 3,
     "allowed_planning_time must be a positive, finite number of seconds, got -1.0"),
    (["--method", "bpnn", "--goal", "1.0", "0.5", "-1.0", "--stiffness-uncertainty", "0.7"], 3,
     "stiffness_uncertainty must be in [0, 0.5] (0.2: +-20 %), got 0.7"),
    (["--method", "bpnn", "--goal", "1.0", "0.5", "-1.0", "--payload-band", "0.3", "0.1"], 3,
     "payload band [0.3, 0.1] kg: payload_upper must not be below payload_lower"),
    (["--method", "bpnn", "--goal", "1.0", "0.5", "-1.0", "--duration", "0",
      "--stiffness-uncertainty", "0.2"], 3, "not planned for by the fastest calm move"),
])
def test_local_refusal_exits_with_the_status_of_its_class(args, status, message):
    r = _plan("--local", *args)
    assert r.returncode == status, r.stderr
    assert message in r.stderr
    assert r.stdout == ""
    assert "Traceback" not in r.stderr


def test_local_band_is_planned_as_the_core_plans_it():
    from flexarm_planner.physics.arm import default_arm
    from flexarm_planner.planning.band import RobustnessBand
    from flexarm_planner.planning.planner import Planner
    from flexarm_planner.resources import default_model_path

    args = ("--local", "--method", "bpnn", "--goal", *map(str, GOAL),
            "--stiffness-uncertainty", "0.2")
    r = _plan(*args)
    assert r.returncode == 0, r.stderr
    assert "planned for the robustness band (stiffness +-20 %; 5 arms)" in r.stdout
    r = _plan(*args, "--json")
    assert r.returncode == 0, r.stderr
    _same_plan(json.loads(r.stdout), Planner(default_arm(), default_model_path()).plan(
        [0.0] * 3, GOAL, 1.0, "bpnn", band=RobustnessBand(0.2)))


@pytest.mark.parametrize("flags, payload_model", [
    ([], "shipped"), (["--payload-model", "none"], None),
    (["--payload-model", "models/general_families_payload.npz"], "shipped")])
def test_local_payload_is_planned_by_the_payload_model_by_default(flags, payload_model):
    """--payload with the shipped model: the shipped payload model plans it on the network path
    as the core's Planner(payload_model=...) does; --payload-model none: the shipped model
    alone, outside its payload range (the seeded short PSO, a warning)."""
    from flexarm_planner.physics.arm import default_arm
    from flexarm_planner.planning.planner import Planner
    from flexarm_planner.resources import default_model_path, default_payload_model_path

    r = _plan("--local", "--json", "--method", "bpnn", "--payload", "50", *flags, "--goal",
              *map(str, GOAL))
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    expected = Planner(default_arm(), default_model_path(), payload_model=(
        default_payload_model_path() if payload_model else None)).plan(
        [0.0] * 3, GOAL, 1.0, "bpnn", payload=50.0)
    _same_plan(d, expected)
    outside = [w for w in d["warnings"] if "outside the model's payload range" in w]
    assert d["fallback"] is (payload_model is None) and bool(outside) is (payload_model is None)


def test_local_payload_model_that_plans_no_payload_is_refused():
    r = _plan("--local", "--method", "bpnn", "--payload", "50", "--payload-model",
              "models/default.npz", "--goal", *map(str, GOAL))
    assert r.returncode == 7, r.stderr
    assert ("model file models/default.npz cannot be the payload model: it declares the payload "
            "range [0, 0] kg") in r.stderr and "Traceback" not in r.stderr


def test_local_allowed_planning_time_cuts_the_search():
    r = _plan("--local", "--json", "--method", "pso", "--allowed-planning-time", "0.2", "--goal",
              *map(str, GOAL))
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["allowed_planning_time"] == 0.2 and d["deadline_reached"] is True
    assert d["planning_time"] <= 0.2 + 0.05 and d["objective"] <= d["objective_qc"]
    assert any("ended the PSO search" in w for w in d["warnings"])


def test_local_negligible_request_says_so():
    r = _plan("--local", "--method", "bpnn", "--duration", "60", "--goal", *map(str, GOAL))
    assert r.returncode == 0, r.stderr
    assert "warning" not in r.stdout
    assert "the quintic's vibration is negligible" in r.stdout and "no search" in r.stdout


def test_exit_statuses_are_distinct_and_documented():
    from flexarm_planner.cli.plan import EXIT_HELP, EXIT_STATUS, USAGE_ERROR
    from flexarm_planner.errors import ErrorCode

    assert set(EXIT_STATUS) == set(ErrorCode) and EXIT_STATUS[ErrorCode.SUCCESS] == 0
    statuses = list(EXIT_STATUS.values()) + [USAGE_ERROR]
    assert len(set(statuses)) == len(statuses)
    r = _plan("--help")
    assert r.returncode == 0
    for code, status in EXIT_STATUS.items():
        line = next(l for l in EXIT_HELP.splitlines() if l.strip().startswith(f"{status} "))
        assert code is ErrorCode.SUCCESS or code.name in line, line
        assert line.strip() in r.stdout


@pytest.mark.ros  # a client node waits on DDS for a service nobody serves
def test_no_planner_is_a_clear_error():
    r = _plan("--timeout", "1", "--goal", *map(str, GOAL), "--service", "/nobody/plan_trajectory")
    assert r.returncode == 8
    assert "no planner serves /nobody/plan_trajectory" in r.stderr


@pytest.mark.ros
def test_service_json_same_keys_and_plan_as_local():
    node = start_node(*cli("planner", "--model", "none", "--ros-args", "-r",
                           f"__ns:={RUN_NAMESPACE}"), ready="planner ready", timeout=60)
    service = ("--service", f"{RUN_NAMESPACE}/plan_trajectory")
    try:
        # the node's warm-up says which copies of the kernels it runs: the setup built them
        assert "ahead-of-time kernels loaded" in node.output, node.output
        r = _plan("--json", "--method", "qc", "--goal", *map(str, GOAL), *service)
        assert r.returncode == 0, r.stderr
        d = json.loads(r.stdout)
        local = json.loads(_plan("--local", "--json", "--method", "qc", "--goal",
                                 *map(str, GOAL)).stdout)
        assert set(d) == set(local) == KEYS
        assert d["points"] == local["points"]
        assert d["objective"] == local["objective"]
        # read back from the response's fields, as the core wrote them
        assert {k: d[k] for k in ("outcome", "candidate", *CANDIDATE_FIELDS)} == {
            k: local[k] for k in ("outcome", "candidate", *CANDIDATE_FIELDS)}
        bad = _plan("--method", "qc", "--goal", "1.0", "0.5", "3.0", *service)
        assert bad.returncode == 3 and "outside the joint limits" in bad.stderr
        no_model = _plan("--method", "bpnn", "--goal", *map(str, GOAL), *service)
        assert no_model.returncode == 4 and "needs a trained model" in no_model.stderr
        calm = ("--json", "--method", "qc", "--goal", *map(str, GOAL), "--duration", "0",
                "--residual-tolerance", "0.1")
        d = json.loads(_plan(*calm, *service).stdout)
        local = json.loads(_plan("--local", *calm).stdout)
        assert set(d) == set(local) == KEYS | {"duration", "residual_amplitude",
                                               "residual_tolerance"}
        # (time_from_start travels as a builtin_interfaces/Duration: nanoseconds)
        assert [p["positions"] for p in d["points"]] == [p["positions"] for p in local["points"]]
        assert d["points"][-1]["time_from_start"] == pytest.approx(local["duration"], abs=1e-9)
        assert (d["duration"], d["residual_amplitude"], d["residual_tolerance"]) == (
            local["duration"], local["residual_amplitude"], 0.1)
    finally:
        node.stop()


def test_local_coupled_guard_notes_its_answer_and_can_be_turned_off():
    """With --refine-model paper a plan the guard replaced says so (the summary prints its
    note; the JSON keeps PlanResult.to_dict()'s keys); --no-coupled-guard plans as
    Planner(refine_model='paper', coupled_guard=False)."""
    from flexarm_planner.physics.arm import default_arm
    from flexarm_planner.planning.planner import Planner
    from flexarm_planner.resources import default_model_path

    start, goal, T = [-1.0503, 1.9595, -0.2941], [0.1442, 0.5576, -2.017], 1.707
    args = ["--local", "--method", "bpnn", "--refine-model", "paper", "--duration", str(T),
            "--start", *map(str, start), "--goal", *map(str, goal)]
    for flag, guard in (([], True), (["--no-coupled-guard"], False)):
        r = _plan(*args, "--json", *flag)
        assert r.returncode == 0, r.stderr
        d = json.loads(r.stdout)
        expected = Planner(default_arm(), model=default_model_path(), refine_model="paper",
                           coupled_guard=guard).plan(start, goal, T, "bpnn")
        _same_plan(d, expected)
    summary = _plan(*args)
    assert summary.returncode == 0 and "the coupled guard: the linearised" in summary.stdout
    # the summary's first line names the outcome beside the candidate
    assert "; guard refined]: predicted J" in summary.stdout.splitlines()[0]


def test_local_coupled_check_notes_its_answer_and_can_be_turned_off():
    """The default refinement's coupled check: a plan it replaced says so (the summary prints
    its note; the JSON keeps PlanResult.to_dict()'s keys); --no-coupled-check plans as
    Planner(coupled_check=False), without the note."""
    from flexarm_planner.physics.arm import default_arm
    from flexarm_planner.planning.planner import Planner
    from flexarm_planner.resources import default_model_path

    # test_coupled_check.py's STEP_BACK: the refined plan rings more than QC on the coupled arm
    start, goal, T = [1.196, -0.6684, -0.2345], [-2.1268, 0.6023, 0.2043], 0.91
    args = ["--local", "--method", "bpnn", "--duration", str(T), "--start", *map(str, start),
            "--goal", *map(str, goal)]
    for flag, check in (([], True), (["--no-coupled-check"], False)):
        r = _plan(*args, "--json", *flag)
        assert r.returncode == 0, r.stderr
        d = json.loads(r.stdout)
        expected = Planner(default_arm(), model=default_model_path(),
                           coupled_check=check).plan(start, goal, T, "bpnn")
        _same_plan(d, expected)
        summary = _plan(*args, *flag)
        assert summary.returncode == 0
        assert ("the coupled model (RK4 at 2 ms) predicts" in summary.stdout) is check


def test_local_refine_model_is_the_planners_and_defaults_to_linearized():
    """--refine-model: the plan the core's Planner(refine_model=...) makes, the CLI's choices
    and default being the planner's (linearized: the blended step after the paper steps)."""
    from flexarm_planner.cli.plan import REFINE_MODEL_CHOICES
    from flexarm_planner.physics.arm import default_arm
    from flexarm_planner.planning.planner import REFINE_MODEL, REFINE_MODELS, Planner
    from flexarm_planner.resources import default_model_path

    assert REFINE_MODEL_CHOICES == REFINE_MODELS and REFINE_MODEL == "linearized"
    goal = [1.0, -0.5, 0.8]
    for flag, model in (([], "linearized"), (["--refine-model", "paper"], "paper")):
        r = _plan("--local", "--json", "--method", "bpnn", *flag, "--duration", "1.4",
                  "--goal", *map(str, goal))
        assert r.returncode == 0, r.stderr
        d = json.loads(r.stdout)
        expected = Planner(default_arm(), model=default_model_path(),
                           refine_model=model).plan([0.0, 0.0, 0.0], goal, 1.4, "bpnn")
        _same_plan(d, expected)
    bad = _plan("--local", "--refine-model", "coupled", "--goal", *map(str, goal))
    assert bad.returncode == 2 and "invalid choice: 'coupled'" in bad.stderr


# ---------------------------------------------------------------- an arm that is not the paper's
TWO_LINK = "config/arms/two_link_lab.yaml"
TRAIN = "flexarm train general --arm ARM_FILE --model models/my_arm.npz"


@pytest.mark.parametrize("method", ["qc", "pso"])
def test_local_qc_and_pso_plan_another_arm_without_any_model(method):
    # the shipped model is for the paper's 3-link arm: qc and pso do not need it
    r = _plan("--local", "--json", "--method", method, "--arm", TWO_LINK, "--goal", "1.0", "-0.5",
              "--allowed-planning-time", "3")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["joint_names"] == ["shoulder", "elbow"]
    assert d["points"][-1]["positions"] == [1.0, -0.5]
    if method == "pso":
        assert d["objective"] < d["objective_qc"]


def test_local_model_none_means_no_model():
    r = _plan("--local", "--method", "bpnn", "--model", "none", "--goal", *map(str, GOAL))
    assert r.returncode == 4, r.stderr
    assert "needs a trained model" in r.stderr and "not found" not in r.stderr


def test_local_model_of_another_arm_is_refused_naming_the_train_command():
    r = _plan("--local", "--method", "qc", "--arm", TWO_LINK, "--model", "models/default.npz",
              "--goal", "1.0", "-0.5")
    assert r.returncode == 7, r.stderr
    assert "model is for a 3-joint arm, this arm has 2" in r.stderr and TRAIN in r.stderr


def test_local_bpnn_on_another_arm_says_the_shipped_model_is_not_for_it():
    r = _plan("--local", "--method", "bpnn", "--arm", TWO_LINK, "--goal", "1.0", "-0.5")
    assert r.returncode == 4, r.stderr
    assert "the shipped model default.npz is not for this arm" in r.stderr and TRAIN in r.stderr


def test_local_config_plans_as_a_node_started_with_that_file(tmp_path):
    """--config reads the node's parameter file (issue 30, part 1): the shipped
    config/planner.yaml plans as the default Planner; a file with other bpnn_* values plans as
    the Planner with those settings (exemplars, refinement steps, blended steps), and the flags
    override the file."""
    from flexarm_planner.physics.arm import default_arm
    from flexarm_planner.planning.planner import Planner
    from flexarm_planner.resources import default_model_path
    from conftest import REPO

    start, goal, T = [0.3, -0.2, 0.1], [1.2, 0.9, -1.4], 1.2
    args = ["--local", "--json", "--method", "bpnn", "--duration", str(T),
            "--start", *map(str, start), "--goal", *map(str, goal)]
    custom = tmp_path / "planner.yaml"
    custom.write_text("/**:\n  ros__parameters:\n    bpnn_exemplars: 0\n    bpnn_refine: 2\n"
                      "    bpnn_blended_steps: 1\n    pso:\n      particles: 40\n")
    arm, model = default_arm(), default_model_path()
    for config, flags, settings in (
            (REPO / "config" / "planner.yaml", [], {}),
            (custom, [], dict(exemplars=0, refine=2, blended_steps=1)),
            (custom, ["--no-coupled-check"],
             dict(exemplars=0, refine=2, blended_steps=1, coupled_check=False))):
        r = _plan(*args, "--config", str(config), *flags)
        assert r.returncode == 0, r.stderr
        d = json.loads(r.stdout)
        expected = Planner(arm, model=model, **settings).plan(start, goal, T, "bpnn")
        _same_plan(d, expected)


@pytest.mark.parametrize("text, message", [
    ("/**:\n  ros__parameters:\n    bpnn_refine: -3\n", "refine must be >= 0, got -3"),
    ("/**:\n  ros__parameters:\n    bpnn_refin: 3\n", "has no setting 'bpnn_refin'"),
    ("sim:\n  ros__parameters:\n    rate: 100.0\n", "no ros__parameters section for the planner"),
    ("/**:\n  ros__parameters:\n    bpnn_coupled_guard: false\n",
     "coupled_guard has no effect with refine_model 'linearized'"),
    ("/**: [", "is not YAML"),
])
def test_local_config_refuses_a_bad_file_with_one_message(tmp_path, text, message):
    bad = tmp_path / "planner.yaml"
    bad.write_text(text)
    r = _plan("--local", "--method", "qc", "--goal", *map(str, GOAL), "--config", str(bad))
    assert r.returncode != 0 and message in r.stderr, r.stderr
