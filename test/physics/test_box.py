"""The box map (issue 34): corrections of a via-point position bent so that it stays strictly
inside the joint limits, the identity wherever there is room to spare."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from flexarm_planner.physics.box import BOX_MARGIN, box_correction, boxed_positions, clear_of_limits

ROOM = np.array([0.0, 0.01, 0.05, 0.3, 2.0])


def test_a_correction_with_room_to_spare_is_applied_bit_for_bit():
    rng = np.random.default_rng(1)
    room_up, room_down = rng.uniform(0.5, 3.0, 1000), rng.uniform(0.5, 3.0, 1000)
    delta = rng.uniform(-1.0, 1.0, 1000) * (np.minimum(room_up, room_down) - BOX_MARGIN)
    np.testing.assert_array_equal(box_correction(delta, room_up, room_down), delta)


@pytest.mark.parametrize("room", ROOM)
def test_no_correction_reaches_or_crosses_a_limit(room):
    delta = np.concatenate([np.linspace(-50, 50, 2001), [1e6, -1e6, 1e300, -1e300]])
    bent = box_correction(delta, room, room)
    assert np.all(np.isfinite(bent))
    if room == 0.0:  # at its limit on both sides: nothing moves it
        assert np.all(bent == 0.0)
        return
    assert np.all(bent <= room) and np.all(bent >= -room)
    band = min(BOX_MARGIN, room)
    far = np.abs(delta) > room + 40 * band
    np.testing.assert_allclose(np.abs(bent[far]), room, rtol=0, atol=1e-12)
    near = np.abs(delta) < room + 5 * band  # strictly inside (further out it rounds to it)
    assert np.all(np.abs(bent[near]) < room)


@pytest.mark.parametrize("room", ROOM[1:])
def test_the_map_is_increasing_and_continuous_with_its_slope(room):
    band = min(BOX_MARGIN, room)
    delta = np.linspace(-room - 3 * band, room + 3 * band, 20001)
    bent = box_correction(delta, room, room)
    assert np.all(np.diff(bent) > 0.0)
    slope = np.diff(bent) / np.diff(delta)
    # the slope is 1 inside the knees and decays as exp(-z / band) beyond: no jump anywhere
    # (the largest change between neighbours is that of the exponential's, h / band)
    assert np.max(np.abs(np.diff(slope))) < 1.01 * (delta[1] - delta[0]) / band
    assert slope[len(slope) // 2] == pytest.approx(1.0, abs=1e-3)  # (h / band off 0)


def test_a_side_without_room_leaves_the_other_side_free():
    np.testing.assert_array_equal(box_correction(np.array([-0.2, 0.2]), 0.0, 1.0), [-0.2, 0.0])


def test_torch_and_numpy_agree_and_the_gradient_is_finite_everywhere():
    rng = np.random.default_rng(2)
    delta = rng.normal(0.0, 1.0, 400) * 2
    up, down = rng.choice(ROOM, 400), rng.choice(ROOM, 400)
    d = torch.tensor(delta, requires_grad=True)
    out = box_correction(d, torch.tensor(up), torch.tensor(down), xp=torch)
    np.testing.assert_allclose(out.detach().numpy(), box_correction(delta, up, down),
                               rtol=0, atol=1e-15)
    out.sum().backward()
    assert torch.all(torch.isfinite(d.grad)) and torch.all(d.grad >= 0.0)
    assert torch.all(d.grad <= 1.0)


def test_positions_stay_inside_the_limits():
    lower, upper = np.array([-1.0, -2.0]), np.array([1.0, 2.0])
    p = np.array([[0.99, -2.0], [0.0, 1.5]])
    moved = boxed_positions(p, np.array([[5.0, -5.0], [-5.0, 5.0]]), lower, upper)
    assert np.all(moved >= lower) and np.all(moved <= upper)
    assert moved[0, 1] == -2.0  # at its limit, pushed outwards: it stays


def test_a_non_positive_margin_is_refused():
    with pytest.raises(ValueError, match="margin must be positive"):
        box_correction(np.zeros(1), 1.0, 1.0, margin=0.0)


def test_the_fast_path_skips_only_corrections_the_map_leaves_as_they_are():
    rng = np.random.default_rng(3)
    lower, upper = np.full(3, -2.0), np.full(3, 2.0)
    for _ in range(2000):
        p = rng.uniform(-2.0, 2.0, 3)
        delta = rng.normal(0.0, 0.5, 3)
        if clear_of_limits(p + delta, lower, upper):
            np.testing.assert_array_equal(boxed_positions(p, delta, lower, upper), p + delta)
