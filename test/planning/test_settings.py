"""PlannerSettings (issue 30, part 1): every knob of the planner in one frozen value, its
defaults in one place, and a setting that the chosen refinement would ignore refused at
construction with a message that says whose it is."""
from __future__ import annotations

import dataclasses

import pytest

from flexarm_planner.physics.arm import default_arm
from flexarm_planner.planning.planner import Planner
from flexarm_planner.planning.pso import PsoSettings
from flexarm_planner.planning.settings import (BLENDED_STEPS, LINEAR_STEP, REFINE_MODEL,
                                              REFINE_STEPS, PlannerSettings)

ARM = default_arm()


def test_defaults_are_the_shipped_nodes():
    s = PlannerSettings()
    assert (s.refine, s.blended_steps, s.refine_model, s.linear_step) == \
        (REFINE_STEPS, BLENDED_STEPS, REFINE_MODEL, LINEAR_STEP)
    assert s.pso == PsoSettings() and s.exemplars == 2 and s.dt == 4e-3
    assert s.active_coupled_check and not s.active_coupled_guard
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.refine = 3  # type: ignore[misc]


def test_the_planner_applies_its_settings_and_keyword_changes():
    p = Planner(ARM, settings=PlannerSettings(refine=3, exemplars=0))
    assert (p.refine, p.exemplars, p.blended_steps) == (3, 0, BLENDED_STEPS)
    q = Planner(ARM, settings=p.settings, refine_model="paper")  # a change on top
    assert q.settings == PlannerSettings(refine=3, exemplars=0, refine_model="paper")
    assert (q.blended_steps, q.coupled_check, q.coupled_guard) == (0, False, True)
    with pytest.raises(TypeError, match="unexpected keyword"):
        Planner(ARM, refine_steps=3)  # a misspelt setting is not silently ignored


@pytest.mark.parametrize("changes, message", [
    (dict(refine=-1), "refine must be >= 0, got -1"),
    (dict(exemplars=1.5), "exemplars must be a whole number, got 1.5"),
    (dict(blended_steps=True), "blended_steps must be a whole number, got True"),
    (dict(dt=0.0), "dt must be a positive number of seconds, got 0.0"),
    (dict(linear_step=float("nan")), "linear_step must be a positive number of seconds"),
    (dict(resolution_duration=0.0), "resolution_duration must be positive or None"),
    (dict(negligible_vibration=-1e-3), "negligible_vibration must be >= 0"),
    (dict(refine_model="coupled"), "refine_model must be one of paper, linearized, got "
                                   "'coupled'"),
    (dict(coupled_check=1), "coupled_check must be true or false, got 1"),
])
def test_an_invalid_setting_is_refused_with_its_message(changes, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        PlannerSettings(**changes)


@pytest.mark.parametrize("changes, message", [
    (dict(refine_model="paper", blended_steps=4), r"blended_steps \(4\) has no effect with "
                                                  "refine_model 'paper'"),
    (dict(refine_model="paper", blended_steps=0), r"blended_steps \(0\) has no effect"),
    (dict(refine_model="paper", coupled_check=False), "coupled_check has no effect with "
                                                      "refine_model 'paper'"),
    (dict(coupled_guard=False), "coupled_guard has no effect with refine_model 'linearized'"),
])
def test_a_setting_of_the_other_refinement_is_refused_not_ignored(changes, message):
    with pytest.raises(ValueError, match=message):
        PlannerSettings(**changes)
    with pytest.raises(ValueError, match=message):
        Planner(ARM, **changes)


def test_each_refinements_own_switches_are_accepted():
    assert not PlannerSettings(refine_model="paper", coupled_guard=False).active_coupled_guard
    assert not PlannerSettings(coupled_check=False).active_coupled_check
    assert PlannerSettings(blended_steps=0).active_blended_steps == 0
    assert PlannerSettings(refine_model="paper").active_blended_steps == 0
