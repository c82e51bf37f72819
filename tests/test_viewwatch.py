"""The view watch (issue 18, docs/tracker.md "A knocked camera"): a whole-image jump of the
keypoints is a displaced view; a body's motion, however fast, is not."""

from __future__ import annotations

import numpy as np

from monotrack.solve import KeypointMatch
from monotrack.track._viewwatch import ViewWatch

PX_PER_M = 450.0  # the synthetic clip's: fx 900 px at 2 m
NAMES = ("hip_center", "knee_center", "ankle_center")


def _kp(pixels, sigma=3.0):
    return [KeypointMatch(n, "thigh", np.zeros(3), np.asarray(p, float), sigma)
            for n, p in zip(NAMES, pixels)]


def _legs(n, rng, noise=1.0, accel_mps2=0.0, hz=4.0):
    """Keypoints of a leg swaying as a whole at ``accel_mps2`` peak (sinusoid), 60 fps."""
    base = np.array([[300.0, 150.0], [330.0, 260.0], [310.0, 370.0]])
    amp = accel_mps2 / (2 * np.pi * hz) ** 2 * PX_PER_M
    out = []
    for k in range(n):
        s = amp * np.sin(2 * np.pi * hz * k / 60.0)
        knee = 15 * np.array([np.cos(k / 9.5), np.sin(k / 9.5)])  # pedalling-like
        out.append(base + [s, 0.4 * s] + np.array([[0, 0], knee, 2 * knee])
                   + rng.normal(0, noise, (3, 2)))
    return out


def _events(frames, watch=None):
    watch = watch or ViewWatch(30.0, 2.5, 30, 1 / 60)
    return [watch.observe(k, _kp(p), PX_PER_M) for k, p in enumerate(frames)], watch


def test_a_body_swaying_at_2_5_g_is_never_a_jump():
    for seed in range(5):
        ev, w = _events(_legs(300, np.random.default_rng(seed), accel_mps2=25.0))
        assert not any(ev) and not w.displaced


def test_a_step_of_the_whole_image_is_a_jump_and_its_return_is_seen():
    legs = _legs(60, np.random.default_rng(1))
    for k in range(20, 25):
        legs[k] = legs[k] + [20.0, 10.0]
    ev, w = _events(legs)
    assert ev[20] == "jumped" and ev[25] == "returned"
    assert [e for k, e in enumerate(ev) if k not in (20, 25)] == [None] * 58
    # displaced on frames 20-24 only, by the step (measured to the jitter's second difference,
    # sqrt(6) x 1 px per coordinate)
    ev, w = _events(legs[:23])
    assert w.displaced and np.allclose(w.offset, [20, 10], atol=2.5 * np.sqrt(6))


def test_one_keypoint_jumping_is_not_a_displaced_view():
    legs = _legs(60, np.random.default_rng(2))
    for k in range(20, 25):
        legs[k][2] = legs[k][2] + [40.0, 20.0]  # the ankle mislabelled
    ev, _ = _events(legs)
    assert not any(ev)


def test_a_view_that_stays_displaced_is_a_moved_camera():
    legs = _legs(80, np.random.default_rng(3))
    for k in range(20, 80):
        legs[k] = legs[k] + [20.0, 10.0]
    ev, w = _events(legs)
    assert ev[20] == "jumped" and ev[50] == "moved"
    assert not w.displaced and not any(ev[51:])


def test_the_state_resumes_exactly():
    legs = _legs(60, np.random.default_rng(4))
    for k in range(20, 60):
        legs[k] = legs[k] + [20.0, 10.0]
    ev, w = _events(legs[:22])
    w2 = ViewWatch(30.0, 2.5, 30, 1 / 60)
    w2.load_state(w.state())
    rest_a = [w.observe(k, _kp(legs[k]), PX_PER_M) for k in range(22, 60)]
    rest_b = [w2.observe(k, _kp(legs[k]), PX_PER_M) for k in range(22, 60)]
    assert rest_a == rest_b and "moved" in rest_a


def test_a_change_of_velocity_is_not_a_step():
    """A whole-leg impact (every keypoint's velocity changes by 15 px a frame at once) passes
    the acceleration bound once; the frame after shows a ramp, not a step: forgotten."""
    legs = _legs(60, np.random.default_rng(5))
    for k in range(20, 60):
        legs[k] = legs[k] + [15.0 * (k - 19), 0.0]
    ev, w = _events(legs)
    assert ev[20] == "jumped" and ev[21] == "not a step"
    assert not any(ev[22:]) and not w.displaced


def test_a_probe_counts_only_for_a_rigid_jump():
    """A probe (a frame searched wider only to look at the view) that shows no event leaves
    the watch as it was; one whose points all jump beyond the bound but not by one image
    vector (a wide search locked onto something else) is no jump; one rigid step is."""
    legs = _legs(40, np.random.default_rng(5), noise=0.3)
    w = ViewWatch(30.0, 2.5, 30, 1 / 60)
    for k in range(20):
        w.observe(k, _kp(legs[k]), PX_PER_M)
    before = w.state()
    assert w.observe(20, _kp(legs[20]), PX_PER_M, probe=True) is None
    assert w.state() == before                   # a probe of a still view: nothing kept
    torn = legs[20] + np.array([[20.0, 10.0], [-20.0, 10.0], [20.0, -10.0]])
    assert w.observe(20, _kp(torn), PX_PER_M, probe=True) is None
    assert w.state() == before and not w.displaced
    assert w.observe(20, _kp(legs[20] + [20.0, 10.0]), PX_PER_M, probe=True) == "jumped"
    assert w.displaced and w.last_jump["probe"]
    # a step as large as the probe's window is visible over a frame's gap, not over a long one
    assert w.reaches(21, 32.0, PX_PER_M, "keypoints")
    assert not w.reaches(30, 32.0, PX_PER_M, "keypoints")
