"""The coupled check (issue 13: "never worse than QC on any request", under the coupled model
too): the linearised refinement's plans are run, with their quintic, on the coupled model itself
(RK4 at COUPLED_CHECK_STEP) before they are answered.  The linearised model that the blended
steps use misjudges some large, fast moves; a plan it calls calm can ring several times more
than the quintic on the arm.  Judged here by an independent computation
(support.coupled_judge.coupled_J: the coupled equations written out and integrated by scipy's
DOP853, not the compiled RK4 that the check runs at 2 ms); the tests of the check's step itself
compare that RK4 (``check_step_J``) with the judge.

The requests are general development requests of seed 11 (`general_requests(arm, 200, 11)`,
indices in the names), written out (rounded to 1e-4 rad and 1 ms; chosen for the shipped
8-head model and the default refinement of 2026-12-22's second session)."""
from __future__ import annotations

import numpy as np
import pytest

from flexarm_planner.physics.arm import default_arm
from flexarm_planner.physics.dynamics import mass_matrix
from flexarm_planner.physics.reference import coupled_energy
from flexarm_planner.physics.trajectory import rest_state
# the check's constants and its coupled model live in planning.safeguards (and are patched
# there), the refinement's retries in planning.refinement (since planner.py's split)
from flexarm_planner.planning import refinement, safeguards
from flexarm_planner.planning.planner import CandidateSource, PlanOutcome, Planner
from flexarm_planner.planning.qc import qc_trajectory
from flexarm_planner.resources import default_model_path
from flexarm_sim.simulator import CoupledSimulator
from support.coupled_judge import (calmed, check_step_J, check_step_J_qc, coupled_J,
                                   coupled_J_qc)

ARM = default_arm()
#: 3.3 rad of joint 1 in 0.91 s: the refined plan rings more than QC on the coupled arm; the
#: step before the last does not
STEP_BACK = ([1.196, -0.6684, -0.2345], [-2.1268, 0.6023, 0.2043], 0.91)      # request 73
#: 0.53 s: the one refinement step made the plan ring; the unrefined head answers
UNREFINED = ([0.6162, -0.6843, 1.2439], [0.8776, -1.6564, 0.8532], 0.529)     # request 188
#: 1.9 s: the refined plan is just calm at the check's step and rings at finer ones (request 73 of
#: 400 of seed 1210421149)
DOUBT = ([1.4804, 1.4522, -2.2803], [-0.476, 0.6442, 0.4671], 1.938)
#: the check passes: the plan stands as it is
CALM = ([1.8724, -0.4894, 0.4376], [-1.0302, 2.3151, -1.5611], 1.334)         # request 0
#: Two requests of the 24,000 random ones of docs/planning.md ("The check's blind spot"; drawn
#: by the trainer's sampler from default_rng([0, 5, 1]), not a development or final set):
#: 1.58 s, its refined plan vibrates in the arm's stiff mode, which RK4 at 2 ms damps away:
#: 0.45 x QC's coupled J at 2 ms, 1.09 x at 1 ms, 1.10 x at 0.5 ms (0.53, 1.45 and 1.48 x
#: before the joint limits by construction, issue 34, changed its refinement's path)
STIFF = ([-1.5841, 1.894, -1.9629], [1.1965, -0.2508, -0.1436], 1.581)        # 7463 of 24,000
#: 0.75 s, 3.9 rad of joint 2: without the refinement's retries of a stuck first step
#: (REFINE_RETRIES = 0) no first-round candidate and no refinement step beats QC, the
#: network's correction at 1/4 (the selection's second round) does under the paper model and
#: rings 1.5 x more than QC on the coupled arm.  (With the retries, the refinement from X0
#: answers it, and none of the 24,000 requests answers with that ringing second round.)
SCALED = ([2.1268, 2.0069, 0.4591], [2.3328, -1.9225, 0.7203], 0.745)         # 19849 of 24,000


@pytest.fixture(scope="module")
def planners():
    model = default_model_path()
    # the rescue search off in both: these tests are of the check alone (test_rescue.py)
    return (Planner(ARM, model=model, rescue=False),
            Planner(ARM, model=model, coupled_check=False, rescue=False))


def test_the_judge_reproduces_the_spec_and_the_simulators_rk4():
    """The judge's own chain and DOP853: M_11(0) = 4412.5 and the quintic's coupled J = 29378
    (../shared/physics-spec.md, reference values, within 0.5 %); the compiled RK4 at the
    simulator's 0.1 ms agrees with it to 1e-6."""
    from support.coupled_judge import _chain, check_step_J

    assert _chain(np.zeros(3))[0][0, 0] == pytest.approx(4412.5, rel=1e-12)
    spec = ([0.0, 0.0, 0.0], [1.5, -1.0, 2.0], 1.0)
    J = coupled_J_qc(spec)
    assert J == pytest.approx(29378.0, rel=5e-3)
    start, goal, T = spec
    assert check_step_J(qc_trajectory(rest_state(start), rest_state(goal), T), 1e-4) == \
        pytest.approx(J, rel=1e-6)


def test_the_check_is_on_by_default_and_only_for_the_linearised_refinement():
    model = default_model_path()
    assert Planner(ARM, model=model).coupled_check
    assert not Planner(ARM, model=model, refine_model="paper").coupled_check  # (the guard's)


@pytest.mark.parametrize("request_, refined_after", [(STEP_BACK, None), (UNREFINED, 0)],
                         ids=["step-back", "unrefined"])
def test_a_plan_that_rings_more_than_qc_on_the_coupled_arm_is_replaced_by_an_earlier_step(
        planners, request_, refined_after):
    before, res = calmed(*planners, request_)
    # an earlier point of the same refinement: fewer steps, same first-round candidate
    assert res.candidate.refined < before.candidate.refined
    assert (res.candidate.source, res.candidate.head) == (before.candidate.source,
                                                          before.candidate.head)
    if refined_after is not None:
        assert res.candidate.refined == refined_after
    assert res.outcome is PlanOutcome.CHECK_EARLIER_STEP and before.outcome is PlanOutcome.PLANNED
    # the note, rendered from the same data: the step the check ran and both candidates
    assert (f"the coupled model (RK4 at 2 ms) predicts that the {before.candidate} plan rings "
            f"more than the quintic on the arm") in res.note
    assert f"answered with the {res.candidate} plan" in res.note
    assert not res.warnings and not res.fallback  # (calmed: not the quintic either)


@pytest.mark.parametrize("request_, coarse_below, rings_by", [
    (DOUBT, 1.0, 1.0),  # 0.81 x QC's coupled J at 2 ms, 1.08 x at 0.5 ms: within the step's error
    (STIFF, 0.5, 1.05),  # 0.45 x at 2 ms, 1.10 x at 0.5 ms: its vibration is in the stiff mode
], ids=["doubt", "stiff"])
def test_a_plan_the_check_step_calls_calm_wrongly_is_caught_at_half_the_step(
        planners, request_, coarse_below, rings_by):
    """The 2 ms run puts the refined plan between COUPLED_CHECK_DOUBT and ``coarse_below`` x
    the quintic's coupled J, though it rings more than ``rings_by`` x QC; the 1 ms run sees it
    ring, and an earlier step, calm on the arm, answers."""
    checked, unchecked = planners
    before, res = calmed(checked, unchecked, request_)
    coarse = check_step_J(before.trajectory, 2e-3) / check_step_J_qc(request_, 2e-3)
    assert safeguards.COUPLED_CHECK_DOUBT < coarse < coarse_below
    assert coupled_J(before.trajectory) > rings_by * coupled_J_qc(request_)
    assert res.outcome is PlanOutcome.CHECK_EARLIER_STEP
    assert f"(RK4 at 1 ms) predicts that the {before.candidate} plan rings more" in res.note
    assert res.candidate.refined < before.candidate.refined


def test_rk4_at_the_check_step_damps_the_stiff_mode_that_half_the_step_keeps():
    """Why the check looks twice (energy conservation as the independent judge): the arm at
    rest, deflected along its stiff mode (529 rad/s) and let go, keeps its energy; RK4 at 2 ms
    keeps under 1 % of it after 1 s, at 1 ms most of it (|R(i w h)|^2 = 0.983 and 0.9996 per
    step), at the simulator's 0.1 ms all of it."""
    theta0 = np.zeros(3)
    w2, modes = np.linalg.eig(np.linalg.solve(mass_matrix(ARM, theta0), np.diag(ARM.stiffness)))
    stiff = modes[:, np.argmax(w2.real)].real
    assert np.sqrt(w2.real.max()) == pytest.approx(529.0, rel=2e-3)
    kept = {}
    for dt in (2e-3, 1e-3, 1e-4):
        sim = CoupledSimulator(ARM, dt=dt, initial_positions=theta0)
        sim.phi = theta0 + 0.01 * stiff / np.abs(stiff).max()
        E0 = float(coupled_energy(ARM, sim.phi, sim.phi_rate, theta0))
        sim.step(int(round(1.0 / dt)))
        kept[dt] = float(coupled_energy(ARM, sim.phi, sim.phi_rate, theta0)) / E0
    assert kept[2e-3] < 0.01
    assert kept[1e-3] > 0.6
    assert kept[1e-4] == pytest.approx(1.0, abs=1e-4)


def test_a_scaled_down_correction_that_rings_more_is_not_answered(planners, monkeypatch):
    """SCALED: the selection's second round (the network's correction at 1/4, never refined)
    is run on the coupled model too; it rings more than QC there, so QC answers, with the
    warning of a fallback and the check's note.  The first round's refinement kept no step from
    X0, so the check did not run the quintic against itself there: one coupled run in all."""
    checked, unchecked = planners
    monkeypatch.setattr(refinement, "REFINE_RETRIES", 0)  # (see SCALED)
    before = unchecked.plan(*SCALED, "bpnn")
    assert before.candidate.scale == 0.25 and before.fallback     # the second round answered
    assert before.outcome is PlanOutcome.SCALED_CORRECTION
    assert coupled_J(before.trajectory) > 1.4 * coupled_J_qc(SCALED)
    original = safeguards.coupled_objective_batch
    calls = []

    def counting(arm, times, coeffs, dt):
        calls.append((len(coeffs), dt, bool(np.array_equal(coeffs[0], coeffs[-1]))))
        return original(arm, times, coeffs, dt)

    monkeypatch.setattr(safeguards, "coupled_objective_batch", counting)
    res = checked.plan(*SCALED, "bpnn")
    assert calls == [(2, 2e-3, False)]          # the scaled plan and its quintic, once
    start, goal, T = SCALED
    assert res.trajectory == qc_trajectory(rest_state(start), rest_state(goal), T)
    assert res.candidate.source is CandidateSource.QC and res.fallback
    assert res.outcome is PlanOutcome.QC_SCALED_RINGS_MORE
    assert (f"predicts that the {before.candidate} plan (the network's correction scaled "
            "down) rings more than the quintic on the arm") in res.note
    assert res.warnings[-1].endswith(
        "its correction scaled down rings more than the quintic on the coupled model: "
        "answered with the QC trajectory")


def test_the_check_step_tells_the_plans_apart_as_a_fine_integration_does(planners):
    """RK4 at COUPLED_CHECK_STEP (2 ms) against the judge (DOP853), the ratio plan / QC: on
    the same side of 1 for every plan above, checked or not, and within 3 % on the answered
    ones.  (On a plan that excites the arm's stiff mode, 529 rad/s, 2 ms is far off: the
    unchecked plan of STEP_BACK is 1.41 x QC at 2 ms, 3.60 x at 1 ms, 3.91 x at 0.2 ms; still
    above 1.)"""
    assert safeguards.COUPLED_CHECK_STEP == 2e-3
    for request_ in (STEP_BACK, UNREFINED, CALM):
        for k, p in enumerate(planners):
            traj = p.plan(*request_, "bpnn").trajectory
            coarse = check_step_J(traj, 2e-3) / check_step_J_qc(request_, 2e-3)
            fine = coupled_J(traj) / coupled_J_qc(request_)
            assert (coarse > 1) == (fine > 1)
            if k == 0:
                assert coarse == pytest.approx(fine, rel=3e-2)


def _coupled_runs(monkeypatch) -> list[tuple[int, float]]:
    """(trajectories, RK4 step s) of every coupled run the safeguards make from now on."""
    calls = []
    original = safeguards.coupled_objective_batch

    def counting(arm, times, coeffs, dt):
        calls.append((len(coeffs), dt))
        return original(arm, times, coeffs, dt)

    monkeypatch.setattr(safeguards, "coupled_objective_batch", counting)
    return calls


def test_a_calm_plan_passes_the_check_unchanged_at_the_cost_of_one_coupled_run(
        planners, monkeypatch):
    checked, unchecked = planners
    calls = _coupled_runs(monkeypatch)
    res = checked.plan(*CALM, "bpnn")
    before = unchecked.plan(*CALM, "bpnn")
    assert calls == [(2, 2e-3)]                             # the plan and its quintic, once
    assert res.note == "" and res.trajectory == before.trajectory
    assert res.outcome is before.outcome is PlanOutcome.PLANNED
    assert res.candidate == before.candidate and res.objective == before.objective
    assert coupled_J(res.trajectory) < coupled_J_qc(CALM)


def test_coupled_ratios_run_the_quintic_once_per_step_with_a_cache(planners, monkeypatch):
    """Safeguards.coupled_ratios with a cache of the quintic's coupled J gives the same ratios
    as without, and runs the quintic once per RK4 step for several plans of one request."""
    checked, _ = planners
    res = checked.plan(*CALM, "bpnn")
    sg = checked.safeguards
    req = checked.request(*CALM)
    times = sg.scoring.times(req)
    coeffs_qc = sg.scoring.score(req, req.x0[None][:0])[3][0]  # the quintic on the plan's knots
    plan = res.trajectory.coefficients
    plain = sg.coupled_ratios(times, coeffs_qc, plan[None])
    batches = _coupled_runs(monkeypatch)
    cache: dict[float, float] = {}
    first = sg.coupled_ratios(times, coeffs_qc, plan[None], cache)
    second = sg.coupled_ratios(times, coeffs_qc, plan[None], cache)
    np.testing.assert_array_equal(first[0], plain[0])
    np.testing.assert_array_equal(second[0], plain[0])
    runs = {dt: sum(n for n, d in batches if d == dt) for _, dt in batches}
    steps = set(cache)
    # the quintic once per step, the plan twice per step it was run at
    assert all(runs[dt] == 1 + 2 for dt in steps)


def test_when_every_step_rings_more_the_quintic_answers_with_a_note(planners, monkeypatch):
    """The coupled model made to call every plan ringing (10 x the quintic's J): the
    refinement's points are tried from the last back to the first-round candidate, in one
    run, then the quintic answers."""
    checked, _ = planners
    seen = []

    def every_plan_rings(self, times, coeffs_qc, coeffs, qc_J=None):
        seen.append(len(coeffs))
        return np.full(len(coeffs), 10.0), np.full(len(coeffs), 2e-3)

    monkeypatch.setattr(safeguards.Safeguards, "coupled_ratios", every_plan_rings)
    res = checked.plan(*STEP_BACK, "bpnn")
    start, goal, T = STEP_BACK
    assert res.trajectory == qc_trajectory(rest_state(start), rest_state(goal), T)
    assert res.candidate.source is CandidateSource.QC and res.objective == res.objective_qc
    assert res.outcome is PlanOutcome.QC_RINGS_MORE
    assert res.note.endswith("and so do the steps before it: answered with the quintic (qc)")
    assert len(seen) == 2 and seen[0] == 1 and seen[1] >= 1   # the earlier points in one run
    assert not res.warnings and not res.fallback


def test_a_plan_just_below_the_quintic_is_judged_again_at_half_the_step(planners, monkeypatch):
    """Where the check's step puts the plan between COUPLED_CHECK_DOUBT and 1 x the quintic's
    coupled J (within that step's error), the ratio is taken again at half the step, and that
    one decides: here the coarse run is made to say 0.9 x, the fine one is the real one (the
    calm plan: 0.07 x, kept)."""
    checked, unchecked = planners
    original = safeguards.coupled_objective_batch
    steps = []

    def coarse_says_0_9(arm, times, coeffs, dt):
        steps.append(dt)
        J = original(arm, times, coeffs, dt)
        if dt == safeguards.COUPLED_CHECK_STEP:
            J[1:] = 0.9 * J[0]
        return J

    monkeypatch.setattr(safeguards, "coupled_objective_batch", coarse_says_0_9)
    assert safeguards.COUPLED_CHECK_DOUBT < 0.9
    res = checked.plan(*CALM, "bpnn")
    assert steps == [2e-3, 1e-3]
    assert res.outcome is PlanOutcome.PLANNED
    assert res.note == "" and res.candidate == unchecked.plan(*CALM, "bpnn").candidate


def test_an_exhausted_allowance_skips_the_check(planners, monkeypatch):
    checked, _ = planners
    full = checked.plan(*CALM, "bpnn")

    def forbidden(*args, **kwargs):
        raise AssertionError("the check ran")

    monkeypatch.setattr(safeguards, "coupled_objective_batch", forbidden)
    res = checked.plan(*CALM, "bpnn", allowed_planning_time=1e-6)
    # no time for refinement steps either: the network's first-round candidate as it is
    assert res.candidate.source is CandidateSource.NETWORK and res.candidate.refined == 0
    assert full.candidate.refined > 0 and res.objective > full.objective
    assert res.outcome is PlanOutcome.PLANNED
    assert res.note == "" and res.objective < res.objective_qc
