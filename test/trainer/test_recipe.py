"""A model for your arm in one command (issue 31, item 4): `flexarm train general --arm` runs
both stages of the shipped model's recipe, resumes after a stop, refuses a stage 1 of another
arm, and the planner takes the model for that arm (and refuses it for another)."""
import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest

from flexarm_planner.physics.arm import default_arm, load_arm
from flexarm_planner.planning.bpnn import BpnnModel, ModelFileError
from flexarm_planner.planning.planner import Planner

REPO = Path(__file__).resolve().parents[2]
TWO_LINK = REPO / "config" / "arms" / "two_link_lab.yaml"
TINY = ["--steps", "12", "--stage2-steps", "8", "--batch-size", "16", "--threads", "1"]




def _train(*args):
    return subprocess.run([sys.executable, "-m", "flexarm_planner.cli", "train", "--no-progress",
                           "general", *args], capture_output=True, text=True, timeout=600)


@pytest.mark.slow
def test_recipe_trains_both_stages_for_another_arm(tmp_path):
    out = tmp_path / "two.npz"
    # a budget of 0 minutes stops at once, checkpointed; the same command resumes
    r = _train("--arm", str(TWO_LINK), "--model", str(out), "--max-minutes", "0", *TINY)
    assert r.returncode == 0 and "rerun the same command to resume" in r.stdout
    assert not out.exists()
    r = _train("--arm", str(TWO_LINK), "--model", str(out), *TINY)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "built for another arm; training without exemplars" in r.stdout
    stage1 = BpnnModel.load(tmp_path / "two_stage1.npz")
    model = BpnnModel.load(out, load_arm(TWO_LINK))
    assert stage1.heads == 1 and model.heads == 8 and model.n_joints == 2
    assert model.training["init_sha256"]  # stage 2 started from stage 1's weights
    # the planner plans that arm with it, and refuses it for the paper's arm
    res = Planner(load_arm(TWO_LINK), model=out).plan([0.0, 0.0], [1.0, -0.5], 1.0,
                                                      method="bpnn")
    assert res.objective <= res.objective_qc
    with pytest.raises(ModelFileError, match="flexarm train general --arm ARM_FILE"):
        Planner(default_arm(), model=out)
    # a rerun finds stage 1 done; a stage 1 of another arm is refused, not reused
    again = _train("--arm", str(TWO_LINK), "--model", str(out), *TINY)
    assert again.returncode == 0 and "going on with stage 2" in again.stdout
    other = dataclasses.replace(load_arm(TWO_LINK), stiffness_override=(500.0, 100.0))
    from flexarm_planner.physics.arm import save_arm
    save_arm(other, tmp_path / "other.yaml")
    refused = _train("--arm", str(tmp_path / "other.yaml"), "--model", str(out), *TINY)
    assert refused.returncode == 1 and "train a model for this arm" in refused.stderr


@pytest.mark.parametrize("name, start, goal", [
    ("two_link_lab", [0.3, -0.4], [1.4, 0.6]),
    ("four_link_boom", [0.3, -0.4, 0.2, 0.0], [1.2, 0.5, -0.6, 0.8]),
])
def test_shipped_example_models_plan_their_arms_on_the_network_path(name, start, goal):
    # models/<name>.npz, made by the recipe (models/<name>_training.md)
    arm = load_arm(REPO / "config" / "arms" / f"{name}.yaml")
    planner = Planner(arm, model=REPO / "models" / f"{name}.npz")
    res = planner.plan(start, goal, 1.2, method="bpnn")
    assert not res.fallback and not res.warnings
    assert res.objective < 0.9 * res.objective_qc
    with pytest.raises(ModelFileError, match=f"model is for a {arm.n}-joint arm, this arm has 3"):
        Planner(default_arm(), model=REPO / "models" / f"{name}.npz")
