"""Triangulation through Q: against cv2.reprojectImageTo3D, cv2.triangulatePoints and projected truth."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from litchi_torch.errors import InputError
from litchi_torch.nn import triangulate as torch_triangulate
from litchi_torch.stereo.calibration import StereoCalibration, rectification_q
from litchi_torch.stereo.matching import MatchResult
from litchi_torch.stereo.triangulate import disparity_to_xyz, triangulate_matches

SIZE = (640, 480)


@pytest.fixture(scope="module")
def rig() -> StereoCalibration:
    """A slightly imperfect 200 mm rig (rotation, distortion), rectified by OpenCV."""
    k1 = np.array([[805.0, 0, 322.0], [0, 803.0, 238.0], [0, 0, 1]])
    k2 = np.array([[798.0, 0, 317.0], [0, 799.0, 243.0], [0, 0, 1]])
    d1, d2 = np.array([-0.1, 0.02, 0, 0, 0]), np.array([-0.08, 0.01, 0, 0, 0])
    r, _ = cv2.Rodrigues(np.array([0.004, -0.01, 0.003]))
    t = np.array([-200.0, 1.5, -2.0])
    r1, r2, p1, p2, q, _, _ = cv2.stereoRectify(
        k1, d1, k2, d2, SIZE, r, t.reshape(3, 1), flags=cv2.CALIB_ZERO_DISPARITY, alpha=0
    )
    tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    e = tx @ r
    f = np.linalg.inv(k2).T @ e @ np.linalg.inv(k1)
    return StereoCalibration(
        K1=k1, D1=d1, K2=k2, D2=d2, R=r, T=t, E=e, F=f, R1=r1, R2=r2, P1=p1, P2=p2, Q=q, image_size=SIZE
    )


def test_q_is_opencvs(rig: StereoCalibration) -> None:
    np.testing.assert_allclose(rectification_q(rig.P1, rig.P2), rig.Q, atol=1e-9)


def test_against_reproject_image_to_3d(rig: StereoCalibration) -> None:
    rng = np.random.default_rng(0)
    disp = rng.uniform(60, 400, (48, 64)).astype(np.float32)
    ref = cv2.reprojectImageTo3D(disp, rig.Q)
    v, u = np.mgrid[0:48, 0:64]
    xyz = disparity_to_xyz(u, v, disp, rig.Q)
    np.testing.assert_allclose(xyz, ref, rtol=1e-5, atol=1e-3)


def test_against_triangulate_points_and_truth(rig: StereoCalibration) -> None:
    # Points in the rectified left frame, projected by P1 / P2, come back through Q.
    rng = np.random.default_rng(1)
    pts = np.c_[rng.uniform(-300, 300, 20), rng.uniform(-200, 200, 20), rng.uniform(400, 1500, 20)]
    h = np.c_[pts, np.ones(20)]
    xl, xr = (h @ rig.P1.T), (h @ rig.P2.T)
    xl, xr = xl[:, :2] / xl[:, 2:], xr[:, :2] / xr[:, 2:]
    np.testing.assert_allclose(xl[:, 1], xr[:, 1], atol=1e-9)  # same rows after rectification
    d = xl[:, 0] - xr[:, 0]
    xyz = disparity_to_xyz(xl[:, 0], xl[:, 1], d, rig.Q)
    np.testing.assert_allclose(xyz, pts, rtol=1e-9)
    tri = cv2.triangulatePoints(rig.P1, rig.P2, xl.T, xr.T)
    np.testing.assert_allclose(xyz, (tri[:3] / tri[3]).T, rtol=1e-6)
    # Depth is f B / d for this rectified rig.
    np.testing.assert_allclose(xyz[:, 2], rig.focal_px * rig.baseline_mm / d, rtol=1e-9)


def test_torch_version_and_gradients(rig: StereoCalibration) -> None:
    uvd = torch.tensor([[300.0, 200.0, 120.0], [410.5, 50.25, 333.0]], dtype=torch.float64, requires_grad=True)
    q = torch.from_numpy(rig.Q)
    out = torch_triangulate.disparity_to_xyz(uvd, q)
    ref = disparity_to_xyz(uvd[:, 0].detach().numpy(), uvd[:, 1].detach().numpy(), uvd[:, 2].detach().numpy(), rig.Q)
    np.testing.assert_allclose(out.detach().numpy(), ref, rtol=1e-12)
    assert torch.autograd.gradcheck(lambda x: torch_triangulate.disparity_to_xyz(x, q), (uvd,))
    with pytest.raises(InputError):
        torch_triangulate.disparity_to_xyz(uvd[:, :2], q)
    with pytest.raises(InputError):
        disparity_to_xyz(np.zeros(2), np.zeros(2), np.ones(2), np.eye(3))


def test_triangulate_matches_fills_matched_only(rig: StereoCalibration) -> None:
    ok = MatchResult(
        (100.0, 100.0, 140.0, 130.0), "matched", "ok", (20.0, 100.0, 60.0, 130.0), 80.0, 0.9, 0, (120.0, 115.0)
    )
    bad = MatchResult((200.0, 100.0, 240.0, 130.0), "rejected", "best NCC 0.40 below threshold 0.6")
    a, b = triangulate_matches([ok, bad], rig.Q)
    np.testing.assert_allclose(a.xyz_mm, disparity_to_xyz(np.array(120.0), np.array(115.0), np.array(80.0), rig.Q))
    assert a.xyz_mm[2] == pytest.approx(rig.focal_px * rig.baseline_mm / 80.0)
    assert b.xyz_mm is None and b == bad
