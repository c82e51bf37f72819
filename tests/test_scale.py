"""Scaling the leg model to a subject's segment lengths and girth."""

from __future__ import annotations

import numpy as np
import pytest

from monotrack.errors import InputError
from monotrack.model import leg_lengths, leg_lengths_from_height, scale_leg


def test_scaled_leg_has_the_given_lengths_and_girth(leg_model):
    cur = leg_lengths(leg_model)
    m = scale_leg(leg_model, thigh=cur["thigh"] * 1.06, shank=cur["shank"] * 0.95, girth=1.08)
    new = leg_lengths(m)
    assert new["thigh"] == pytest.approx(cur["thigh"] * 1.06, rel=1e-12)
    assert new["shank"] == pytest.approx(cur["shank"] * 0.95, rel=1e-12)
    for part in ("thigh", "shank"):
        a = np.asarray(leg_model.parts[part].mesh.vertices)
        b = np.asarray(m.parts[part].mesh.vertices)
        # the segments lie along z in the rest frame: x, y scale by the girth
        np.testing.assert_allclose(b[:, :2], 1.08 * a[:, :2], atol=1e-12)
    # the knee DOFs turn about the new knee centre
    for d in m.dofs:
        np.testing.assert_allclose(d.center, m.landmarks["knee_center"].point, atol=1e-12)


def test_scaled_leg_moves_rigidly_with_its_knee(leg_model):
    """The ankle of the scaled model stays at its new shank length from the knee at any flexion."""
    m = scale_leg(leg_model, thigh=0.40, shank=0.45)
    for q in ([0.0, 0, 0], [1.2, 0.1, -0.05]):
        hip, knee, ankle = (m.transform_points(m.landmarks[n].part, m.landmarks[n].point[None],
                                               np.eye(4), q)[0]
                            for n in ("hip_center", "knee_center", "ankle_center"))
        assert np.linalg.norm(knee - hip) == pytest.approx(0.40, abs=1e-12)
        assert np.linalg.norm(ankle - knee) == pytest.approx(0.45, abs=1e-12)


def test_unit_scale_is_the_same_model(leg_model):
    m = scale_leg(leg_model)
    for part in leg_model.part_names:
        np.testing.assert_allclose(m.parts[part].mesh.vertices, leg_model.parts[part].mesh.vertices,
                                   atol=1e-15)


def test_lengths_from_height():
    L = leg_lengths_from_height(1.80)
    assert L["thigh"] == pytest.approx(0.441) and L["shank"] == pytest.approx(0.4428)


@pytest.mark.parametrize("kw, field", [(dict(thigh=-0.4), "thigh"), (dict(shank="x"), "shank"),
                                       (dict(girth=float("nan")), "girth")])
def test_bad_scales_name_the_field(leg_model, kw, field):
    with pytest.raises(InputError, match=field):
        scale_leg(leg_model, **kw)
