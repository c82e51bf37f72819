"""Qualisys .qca.txt calibration reader: conversion numbers, errors, the Pose2Sim demo file."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from monotrack.camera import Camera, adapt_to_video, load_qualisys
from monotrack.clips import require_clip
from monotrack.errors import InputError

# Two cameras with round numbers. camA: identity transform (Qualisys camera axes = world axes),
# centre (1000, 2000, 3000) mm; fov_video offset (8, 4) so the principal point moves.
# camB: a quarter turn about z, centre at the origin, a "Video" model.
QCA = """<?xml version='1.0' encoding='ASCII'?>
<calibration type="regular">
  <cameras>
    <camera active="1" avg-residual="0.4" model="none" serial="camA">
      <fov_video bottom="483" left="8" right="647" top="4"/>
      <transform r11="1" r12="0" r13="0" r21="0" r22="1" r23="0" r31="0" r32="0" r33="1"
                 x="1000" y="2000" z="3000"/>
      <intrinsic centerPointU="20992" centerPointV="15616" focalLengthU="51200"
                 focalLengthV="51264" radialDistortion1="-6.4" radialDistortion2="3.2"
                 radialDistortion3="0.64" skew="0" tangentalDistortion1="0.064"
                 tangentalDistortion2="-0.128"/>
    </camera>
    <camera active="1" avg-residual="0.5" model="Miqus Video" serial="camB">
      <fov_video bottom="1079" left="0" right="1919" top="0"/>
      <transform r11="0" r12="-1" r13="0" r21="1" r22="0" r23="0" r31="0" r32="0" r33="1"
                 x="0" y="0" z="0"/>
      <intrinsic centerPointU="61440" centerPointV="34560" focalLengthU="96000"
                 focalLengthV="96000" radialDistortion1="0" radialDistortion2="0"
                 tangentalDistortion1="0" tangentalDistortion2="0"/>
    </camera>
    <camera active="1" model="Oqus 7+" serial="marker-only">
      <fov_video bottom="1023" left="0" right="1023" top="0"/>
      <transform r11="1" r12="0" r13="0" r21="0" r22="1" r23="0" r31="0" r32="0" r33="1"
                 x="0" y="0" z="0"/>
      <intrinsic centerPointU="32768" centerPointV="32768" focalLengthU="64000"
                 focalLengthV="64000" radialDistortion1="0" radialDistortion2="0"
                 tangentalDistortion1="0" tangentalDistortion2="0"/>
    </camera>
  </cameras>
</calibration>
"""


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "calib.qca.txt"
    p.write_text(text)
    return p


def test_conversion_numbers(tmp_path):
    cams = load_qualisys(write(tmp_path, QCA))
    assert list(cams) == ["camA", "camB"]  # file order, marker-only camera dropped
    a, a_T_w = cams["camA"]
    assert (a.width, a.height) == (640, 480)
    assert (a.fx, a.fy) == (800.0, 801.0)
    assert (a.cx, a.cy) == (20992 / 64 - 8, 15616 / 64 - 4) == (320.0, 240.0)
    np.testing.assert_allclose(a.dist, [-0.1, 0.05, 0.001, -0.002, 0.01], rtol=1e-12)
    # R = diag(1, -1, -1) M; t = -R C, C in metres
    np.testing.assert_allclose(a_T_w, [[1, 0, 0, -1.0], [0, -1, 0, 2.0], [0, 0, -1, 3.0],
                                       [0, 0, 0, 1]], atol=1e-15)
    b, b_T_w = cams["camB"]
    assert (b.width, b.height, b.fx, b.cx, b.cy) == (1920, 1080, 1500.0, 960.0, 540.0)
    assert not b.has_distortion
    np.testing.assert_allclose(b_T_w[:3, :3], [[0, -1, 0], [-1, 0, 0], [0, 0, -1]], atol=1e-15)
    np.testing.assert_allclose(b_T_w[:3, 3], 0.0, atol=1e-15)
    # the camera centre maps to the camera-frame origin, the Qualisys -z axis to OpenCV +z
    C = np.array([1.0, 2.0, 3.0, 1.0])
    np.testing.assert_allclose(a_T_w @ C, [0, 0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(a_T_w[:3, :3] @ [0, 0, -1], [0, 0, 1], atol=1e-15)


def test_video_only_false_keeps_marker_cameras(tmp_path):
    cams = load_qualisys(write(tmp_path, QCA), video_only=False)
    assert list(cams) == ["camA", "camB", "marker-only"]
    assert cams["marker-only"][0].fx == 1000.0


def _expect(path: Path, field: str, match: str):
    with pytest.raises(InputError, match=match) as info:
        load_qualisys(path)
    assert info.value.file == str(path)
    assert info.value.field == field
    return info.value


def test_missing_attribute_names_file_and_field(tmp_path):
    p = write(tmp_path, QCA.replace('focalLengthU="96000"', ""))
    err = _expect(p, "cameras/camera[1].intrinsic.focalLengthU", "missing attribute")
    assert str(p) in str(err) and "cameras/camera[1].intrinsic.focalLengthU" in str(err)


def test_missing_element(tmp_path):
    text = re.sub(r'<fov_video bottom="483"[^>]*/>', "", QCA)
    _expect(write(tmp_path, text), "cameras/camera[0]", "missing element <fov_video>")


def test_non_numeric(tmp_path):
    _expect(write(tmp_path, QCA.replace('x="1000"', 'x="1,0"')),
            "cameras/camera[0].transform.x", "expected a number, got '1,0'")
    _expect(write(tmp_path, QCA.replace('r33="1"\n                 x="1000"',
                                        'r33="nan"\n                 x="1000"')),
            "cameras/camera[0].transform.r33", "finite")


def test_no_cameras(tmp_path):
    _expect(write(tmp_path, "<calibration><cameras/></calibration>"), "cameras", "no <cameras>")
    only_marker = re.sub(r'<camera active="1" avg-residual.*?</camera>', "", QCA, flags=re.S)
    _expect(write(tmp_path, only_marker), "cameras", "no video camera")


def test_other_errors(tmp_path):
    with pytest.raises(InputError, match="cannot read"):
        load_qualisys(tmp_path / "absent.qca.txt")
    with pytest.raises(InputError, match="not valid XML"):
        load_qualisys(write(tmp_path, "<calibration><cameras>"))
    _expect(write(tmp_path, QCA.replace('r11="1" r12="0"', 'r11="2" r12="0"', 1)),
            "cameras/camera[0].transform", "not a rotation")
    _expect(write(tmp_path, QCA.replace('skew="0"', 'skew="0.5"')),
            "cameras/camera[0].intrinsic.skew", "skew")
    _expect(write(tmp_path, QCA.replace('serial="camB"', 'serial="camA"')),
            "cameras/camera[1].serial", "repeated")
    with pytest.raises(InputError, match="positive"):
        load_qualisys(write(tmp_path, QCA.replace('focalLengthU="51200"', 'focalLengthU="-5"')))


def test_adapt_to_video():
    cam = Camera(1088, 1920, 1681.0, 1681.0, 533.0, 948.0, [-7e-4, 2e-3, 1e-5, 1e-5, 0])
    s = 1080 / 1088
    out = adapt_to_video(cam, 1080, 1920, (s, s), (0.0, 7.0))
    assert (out.width, out.height) == (1080, 1920)
    np.testing.assert_allclose([out.fx, out.fy, out.cx, out.cy],
                               [s * 1681.0, s * 1681.0, s * 533.0, s * 948.0 + 7.0])
    np.testing.assert_array_equal(out.dist, cam.dist)
    # a projected point moves exactly as u' = s u, v' = s v + 7
    X = np.array([[0.3, -0.4, 3.0]])
    uv, _ = cam.project(X)
    uv2, _ = out.project(X)
    np.testing.assert_allclose(uv2, uv * s + [0.0, 7.0], atol=1e-9)
    default = adapt_to_video(cam, 544, 960)  # halved: default scale = size ratio
    assert (default.fx, default.cx) == (840.5, 266.5)
    with pytest.raises(InputError, match="positive"):
        adapt_to_video(cam, 1080, 1920, (0.0, 1.0))


def test_pose2sim_demo_calibration():
    """The real file: Pose2Sim's numbers, cameras around the subject looking at one point."""
    folder = require_clip("pose2sim")
    cams = load_qualisys(folder / "Pose2Sim/Demo_SinglePerson/calibration/Calib.qca.txt")
    assert list(cams) == ["cam01", "cam02", "cam03", "cam04"]
    cam, c_T_w = cams["cam01"]
    assert (cam.width, cam.height) == (1088, 1920)
    assert cam.fx == pytest.approx(107599.671875 / 64)
    assert cam.cy == pytest.approx(60680.792969 / 64)
    assert cam.dist[0] == pytest.approx(-0.046183 / 64)
    centres, axes = [], []
    for cam, c_T_w in cams.values():
        R = c_T_w[:3, :3]
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-9)
        centres.append(-R.T @ c_T_w[:3, 3])
        axes.append(R[2])  # optical axis in the world frame
    np.testing.assert_allclose(centres[0], [1.4602, -1.9092, 1.8965], atol=1e-4)
    # the point nearest to the four optical axes is 3-4 m in front of every camera, < 0.2 m off
    A = sum(np.eye(3) - np.outer(a, a) for a in axes)
    b = sum((np.eye(3) - np.outer(a, a)) @ c for a, c in zip(axes, centres))
    p = np.linalg.solve(A, b)
    for c, a in zip(centres, axes):
        depth = (p - c) @ a
        assert 3.0 < depth < 4.0
        assert np.linalg.norm(p - c - depth * a) < 0.2
