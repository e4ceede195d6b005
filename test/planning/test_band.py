"""A robustness band (issue 33 item 2): the request's uncertainty, the arms it samples, and
plans for it that are never worse than the quintic at any sampled arm, judged independently
(the paper model by DOP853, the coupled simulator at 0.1 ms)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flexarm_planner.errors import MotorLimitError, PlanningRequestError
from flexarm_planner.evaluation.protocol import DEVELOPMENT_SEED, general_requests
from flexarm_planner.physics.arm import default_arm
from flexarm_planner.physics.coupled import simulate
from flexarm_planner.planning.band import NOMINAL, BandSample, RobustnessBand
from flexarm_planner.planning.planner import Planner
from flexarm_planner.planning.qc import qc_trajectory
from flexarm_planner.planning.robust import band_arms
from flexarm_planner.resources import default_model_path
from support.independent import paper_J

ARM = default_arm()
BAND = RobustnessBand(0.2)


@pytest.fixture(scope="module")
def planner():
    return Planner(ARM, default_model_path())


@pytest.fixture(scope="module")
def requests():
    return general_requests(ARM, 4, DEVELOPMENT_SEED)


# ---------------------------------------------------------------------------- the band itself

@pytest.mark.parametrize("kw, match", [
    ({"stiffness_uncertainty": -0.1}, r"stiffness_uncertainty must be in \[0, 0.5\]"),
    ({"stiffness_uncertainty": 0.8}, r"stiffness_uncertainty must be in \[0, 0.5\]"),
    ({"stiffness_uncertainty": float("nan")}, "stiffness_uncertainty must be a finite"),
    ({"stiffness_uncertainty": "a lot"}, "stiffness_uncertainty: expected a relative number"),
    ({"stiffness_uncertainty": True}, "stiffness_uncertainty: expected"),
    ({"payload_lower": -1.0, "payload_upper": 1.0}, "payload_lower must be >= 0 kg"),
    ({"payload_lower": 0.3, "payload_upper": 0.1}, "payload_upper must not be below"),
    ({"payload_upper": float("inf")}, "payload_upper must be a finite"),
    ({"stiffness_uncertainty": 0.2, "stiffness_samples": 4}, "odd integer >= 3"),
    ({"stiffness_uncertainty": 0.2, "stiffness_samples": 1}, "odd integer >= 3"),
])
def test_band_refuses_values_out_of_range(kw, match):
    with pytest.raises(PlanningRequestError, match=match):
        RobustnessBand(**kw)


def test_nominal_band_is_inactive_and_samples_the_nominal_arm_alone():
    assert not NOMINAL.active
    assert NOMINAL.samples(0.0) == (BandSample(1.0, 0.0),)
    assert RobustnessBand(0.1).active and RobustnessBand(0, 0, 0.2).active


def test_stiffness_band_samples_evenly_with_the_nominal_arm_first():
    samples = BAND.samples(0.0)
    assert samples[0] == BandSample(1.0, 0.0)
    assert sorted(s.stiffness_factor for s in samples) == pytest.approx([0.8, 0.9, 1.0, 1.1, 1.2])
    assert RobustnessBand(0.2, stiffness_samples=3).stiffness_factors().tolist() == \
        pytest.approx([0.8, 1.0, 1.2])


def test_payload_band_samples_both_ends_at_every_stiffness_and_the_request_payload():
    band = RobustnessBand(0.1, 0.0, 0.4, stiffness_samples=3)
    samples = band.samples(0.2)
    assert samples[0] == BandSample(1.0, 0.2)
    assert sorted((round(s.stiffness_factor, 12), s.payload) for s in samples[1:]) == sorted(
        (f, q) for f in (0.9, 1.0, 1.1) for q in (0.0, 0.4))
    assert len(samples) == 7


def test_band_arms_scale_every_spring_and_carry_the_sample_payload():
    band = RobustnessBand(0.2, 0.0, 0.3, stiffness_samples=3)
    samples, arms = band_arms(ARM, 0.0, band, 0.0)
    assert arms[0] is ARM
    for s, a in zip(samples, arms):
        assert np.asarray(a.stiffness) == pytest.approx(s.stiffness_factor
                                                        * np.asarray(ARM.stiffness))
        assert a.payload == pytest.approx(ARM.payload + s.payload)
        assert a.masses == ARM.masses and a.lengths == ARM.lengths


# ---------------------------------------------------------------------------- the request

def test_request_payload_outside_the_band_is_refused(planner):
    with pytest.raises(PlanningRequestError, match=r"payload 0.5 kg is outside the request's "
                                                   r"payload band \[0, 0.2\] kg"):
        planner.request(np.zeros(3), np.full(3, 0.5), 1.0, payload=0.5,
                        band=RobustnessBand(0.0, 0.0, 0.2))


def test_band_whose_heaviest_payload_breaks_the_motor_limits_is_refused(planner):
    start, goal = np.zeros(3), np.array([0.5, -0.8, 1.0])
    planner.request(start, goal, 0.4)  # the arm alone can make this move
    with pytest.raises(MotorLimitError, match="carrying a payload of 1000 kg cannot keep"):
        planner.request(start, goal, 0.4, band=RobustnessBand(0.0, 0.0, 1000.0))


def test_request_band_must_be_a_band(planner):
    with pytest.raises(PlanningRequestError, match="band: expected a RobustnessBand"):
        planner.request(np.zeros(3), np.full(3, 0.5), 1.0, band=0.2)


# ---------------------------------------------------------------------------- plans for it

def test_inactive_band_plans_exactly_as_without_one(planner, requests):
    S, G, T = requests
    a = planner.plan(S[0], G[0], T[0])
    b = planner.plan(S[0], G[0], T[0], band=RobustnessBand())
    assert np.array_equal(a.trajectory.knots, b.trajectory.knots)
    assert a.candidate == b.candidate


@pytest.mark.parametrize("index", range(4))
def test_band_plan_is_no_worse_than_qc_at_any_sampled_arm(planner, requests, index):
    """At every arm the band samples, the plan's J (DOP853 of the paper model) is at most the
    quintic's on that arm, within the scoring step's error; the coupled simulator (RK4 at
    0.1 ms, not the planner's 2 ms check) agrees within the check's resolution."""
    S, G, T = requests
    res = planner.plan(S[index], G[index], T[index], band=BAND)
    assert "planned for the robustness band (stiffness +-20 %; 5 arms)" in res.note
    qc = qc_trajectory(res.trajectory.knots[0], res.trajectory.knots[-1], T[index])
    _, arms = band_arms(ARM, 0.0, BAND, 0.0)
    for arm in arms:
        assert paper_J(arm, res.trajectory) <= paper_J(arm, qc) * (1 + 5e-3)
        if res.candidate.refined:  # the coupled check judged it (X0 itself is the quintic)
            Jc = simulate(arm, res.trajectory, dt=1e-4, t_after=1.0).J
            Jc_qc = simulate(arm, qc, dt=1e-4, t_after=1.0).J
            assert Jc <= Jc_qc * 1.1


def test_band_plan_vibrates_less_over_the_band_than_the_nominal_plan(planner, requests):
    """What the band buys: over the band's arms (mean of J / J_qc, DOP853), the band plans of
    the requests do better than the nominal plans."""
    S, G, T = requests
    _, arms = band_arms(ARM, 0.0, BAND, 0.0)
    banded, nominal = [], []
    for i in range(len(T)):
        qc = qc_trajectory(np.c_[S[i], np.zeros((3, 2))], np.c_[G[i], np.zeros((3, 2))], T[i])
        J_qc = np.array([paper_J(a, qc) for a in arms])
        for out, band in ((banded, BAND), (nominal, None)):
            traj = planner.plan(S[i], G[i], T[i], band=band).trajectory
            out.append(np.mean([paper_J(a, traj) for a in arms] / J_qc))
    assert np.mean(banded) < np.mean(nominal)


def test_pso_with_a_band_searches_on_the_band(requests):
    """PSO for a band: its answer is no worse than QC at any sampled arm (the selection over
    the band) and its search ran on the band's objective (mean of J / J_qc, <= 1 at X0)."""
    from flexarm_planner.planning.pso import PsoSettings
    S, G, T = requests
    small = dataclasses.replace(PsoSettings(), particles=12, iterations=8, polish_iterations=5)
    pl = Planner(ARM, pso=small)
    res = pl.plan(S[1], G[1], T[1], method="pso", band=RobustnessBand(0.2, stiffness_samples=3))
    assert "3 arms" in res.note
    qc = qc_trajectory(res.trajectory.knots[0], res.trajectory.knots[-1], T[1])
    _, arms = band_arms(ARM, 0.0, RobustnessBand(0.2, stiffness_samples=3), 0.0)
    ratios = [paper_J(a, res.trajectory) / paper_J(a, qc) for a in arms]
    assert max(ratios) <= 1.0 + 5e-3
    assert np.mean(ratios) < 0.9  # a real search, not the quintic


def test_band_with_a_payload_interval_plans_for_the_heaviest_and_lightest(planner, requests):
    S, G, T = requests
    band = RobustnessBand(0.0, 0.0, 0.3)
    res = planner.plan(S[2], G[2], T[2], band=band)
    assert "payload 0-0.3 kg" in res.note
    qc = qc_trajectory(res.trajectory.knots[0], res.trajectory.knots[-1], T[2])
    for q in (0.0, 0.3):
        arm = dataclasses.replace(ARM, payload=ARM.payload + q)
        assert paper_J(arm, res.trajectory) <= paper_J(arm, qc) * (1 + 5e-3)


# ---------------------------------------------------------------------------- what a band plan costs

def test_band_steps_sum_the_corner_arms_nominal_softest_and_stiffest(planner):
    """The systems of a band's steps: the nominal arm and the softest and stiffest sampled arm
    at each end of the payload interval, not every sampled arm."""
    stiff = planner.robust_planning(BAND, 0.0)
    factors = [s.stiffness_factor for s in stiff.samples]
    assert [factors[k] for k in stiff.corners] == [1.0, 0.8, 1.2]
    both = planner.robust_planning(RobustnessBand(0.2, 0.0, 0.3), 0.0)
    picked = {(both.samples[k].stiffness_factor, both.samples[k].payload) for k in both.corners}
    assert picked == {(1.0, 0.0), (0.8, 0.0), (1.2, 0.0), (0.8, 0.3), (1.2, 0.3)}
    assert both.corners[0] == 0  # nominal first


def test_band_scores_every_sampled_arm_as_that_arms_own_scoring_does(planner, requests):
    """The band's J of each candidate on each sampled arm (one shared run of the commanded
    dynamics per payload) is, bit for bit, what that arm's own scoring gives."""
    S, G, T = requests
    band = RobustnessBand(0.2, 0.0, 30.0)
    robust = planner.robust_planning(band, 0.0)
    assert len({float(robust.samples[j].payload) for j in range(len(robust.samples))}) == 2
    req = planner.request(S[0], G[0], T[0])
    cands = req.x0 + np.random.default_rng(5).normal(scale=0.05, size=(3,) + req.x0.shape)
    Js, inside, knots, coeffs = robust.score(req, cands)
    assert Js.shape == (len(robust.arms), 4)
    for k, sc in enumerate(robust.scorings):
        J, inside_k, knots_k, coeffs_k = sc.score(req, cands)
        np.testing.assert_array_equal(Js[k], J)
        np.testing.assert_array_equal(coeffs, coeffs_k)
    assert len(set(Js[:, 1].tolist())) == len(robust.arms)


def test_band_plan_takes_at_most_the_band_budgets_of_steps(planner, requests):
    """A band plan takes at most BAND_REFINE_STEPS + BAND_BLENDED_STEPS Gauss-Newton steps
    (each of its tried points is scored on every sampled arm)."""
    from flexarm_planner.planning.robust import BAND_BLENDED_STEPS, BAND_REFINE_STEPS
    S, G, T = requests
    for i in range(len(T)):
        res = planner.plan(S[i], G[i], T[i], band=BAND)
        assert res.candidate.refined <= BAND_REFINE_STEPS + BAND_BLENDED_STEPS


def test_band_check_runs_the_nominal_arm_and_the_arms_the_linearised_model_doubts(
        planner, requests, monkeypatch):
    """The band's coupled check runs the plan on the nominal arm always, and on another sampled
    arm exactly where the linearised coupled model does not put it below BAND_CHECK_GATE x that
    arm's quintic."""
    from flexarm_planner.planning import robust, safeguards
    S, G, T = requests
    stiff = planner.robust_planning(BAND, 0.0)
    ran, fines = [], []
    original = safeguards.Safeguards.coupled_ratios

    def counted(self, times, coeffs_qc, coeffs, qc_J=None, *, fine=False):
        ran.append(next(k for k, sg in enumerate(stiff.safeguards) if sg is self))
        fines.append(fine)
        return original(self, times, coeffs_qc, coeffs, qc_J, fine=fine)

    monkeypatch.setattr(safeguards.Safeguards, "coupled_ratios", counted)
    gated = []
    original_calm = robust._Gate.calm

    def calm(self, k, coeffs):
        out = original_calm(self, k, coeffs)
        gated.append((k, out))
        return out

    monkeypatch.setattr(robust._Gate, "calm", calm)
    res = planner.plan(S[0], G[0], T[0], band=BAND)
    assert res.candidate.refined and "rings more" not in res.note
    assert ran[0] == 0  # the nominal arm first, ungated
    assert sorted(ran[1:]) == sorted(k for k, calm_ in gated if not calm_)
    assert {k for k, _ in gated} == set(range(1, len(stiff.arms)))
    # the nominal arm at the check's step (the finer one only where it doubts), the arms past
    # the gate at the finer step at once
    assert [f for k, f in zip(ran, fines)] == [k != 0 for k in ran]


def test_fine_coupled_ratio_is_the_half_step_ratio(planner, requests):
    """``coupled_ratios(..., fine=True)`` (a band arm past the gate) is the coupled J / J_qc at
    half the check's step, as the second look takes it, run at once."""
    from flexarm_planner.physics.coupled import coupled_objective_batch
    from flexarm_planner.planning.safeguards import COUPLED_CHECK_STEP
    S, G, T = requests
    req = planner.request(S[1], G[1], T[1])
    times = planner.scoring.times(req)
    cands = req.x0 + np.random.default_rng(7).normal(scale=0.05, size=(1,) + req.x0.shape)
    _, _, _, coeffs = planner.scoring.score(req, cands)  # QC first, on the same knots
    ratios, steps = planner.safeguards.coupled_ratios(times, coeffs[0], coeffs[1:], fine=True)
    J = coupled_objective_batch(ARM, times, coeffs, COUPLED_CHECK_STEP / 2)
    assert steps.tolist() == [COUPLED_CHECK_STEP / 2]
    assert ratios[0] == J[1] / J[0] and J[1] != J[0]


def test_band_linearised_J_of_spring_mates_is_each_arms_own(planner, requests):
    """The linearised coupled J of the band's arms that differ in their springs only, from one
    run of the commanded motion, is bit for bit each arm's own, and differs between them."""
    S, G, T = requests
    robust = planner.robust_planning(BAND, 0.0)
    req = planner.request(S[2], G[2], T[2])
    times = planner.scoring.times(req)
    cands = req.x0 + np.random.default_rng(8).normal(scale=0.05, size=(1,) + req.x0.shape)
    _, _, _, coeffs = planner.scoring.score(req, cands)  # QC and the candidate
    h = planner.settings.linear_step
    k_arms = np.stack([a.arrays().k for a in robust.arms])
    J = robust.refinements[0].linear_J_stiffnesses(req, times, coeffs, h, k_arms)
    for j, rf in enumerate(robust.refinements):
        np.testing.assert_array_equal(J[j], rf.linear_J(req, times, coeffs, h))
    assert len(set(J[:, 0].tolist())) == len(robust.arms)
