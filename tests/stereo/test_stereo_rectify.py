"""Rectification module: cv2.remap parity, gradients, ONNX, row agreement of real corners, bad input."""

from __future__ import annotations

import glob

import cv2
import numpy as np
import pytest
import torch

from litchi_torch.errors import CalibrationError, InputError
from litchi_torch.nn.rectify import Rectifier, StereoRectifier, check_row_alignment, rectify_image, row_misalignment
from litchi_torch.sessions import make_session
from litchi_torch.stereo.calibration import StereoCalibration
from litchi_torch.stereo.calibration_fit import calibrate_stereo
from litchi_torch.stereo.chessboard import detect_chessboard


def _maps(w: int, h: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Rectification-like maps from a made-up camera (distortion, a small rotation, a new K)."""
    rng = np.random.default_rng(seed)
    k = np.array([[0.9 * w, 0, w / 2 - 0.3], [0, 0.9 * w, h / 2 + 0.2], [0, 0, 1.0]])
    dist = np.array([-0.2, 0.05, 1e-3, -1e-3, 0.0])
    rot, _ = cv2.Rodrigues(rng.normal(0, 0.02, 3))
    p = np.c_[k * [[0.95], [0.95], [1]], np.zeros(3)]
    return cv2.initUndistortRectifyMap(k, dist, rot, p, (w, h), cv2.CV_32FC1)


def _valid(mx: np.ndarray, my: np.ndarray, w: int, h: int) -> np.ndarray:
    return (mx >= 0) & (mx <= w - 1) & (my >= 0) & (my <= h - 1)


@pytest.mark.parametrize("size", [(64, 48), (97, 61)])
def test_matches_cv2_remap_float32(size) -> None:
    w, h = size
    mx, my = _maps(w, h)
    img = np.random.default_rng(1).random((h, w, 3), dtype=np.float32)
    ref = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    rect = Rectifier(mx, my, (w, h))
    out = rect(torch.from_numpy(img).permute(2, 0, 1)[None])[0].permute(1, 2, 0).numpy()
    valid = _valid(mx, my, w, h)
    assert valid.mean() > 0.8
    assert np.abs(out - ref)[valid].max() < 1e-3
    np.testing.assert_array_equal(rect.valid_mask().numpy(), valid)
    # Batches share the maps.
    batch = torch.from_numpy(img).permute(2, 0, 1)[None].repeat(2, 1, 1, 1)
    assert torch.equal(rect(batch)[0], rect(batch)[1])


def test_gradcheck() -> None:
    w, h = 9, 7
    mx, my = _maps(w, h)
    img = torch.rand(1, 2, h, w, dtype=torch.float64, requires_grad=True)
    mxt = torch.from_numpy(mx).double()[None].requires_grad_(True)
    myt = torch.from_numpy(my).double()[None]
    assert torch.autograd.gradcheck(lambda x: Rectifier(mx, my, (w, h))(x), (img,))
    assert torch.autograd.gradcheck(lambda x, m: rectify_image(x, m, myt), (img, mxt), atol=1e-5)


def test_onnx_export_matches_onnxruntime(tmp_path) -> None:
    w, h = 40, 30
    mx, my = _maps(w, h)
    rect = Rectifier(mx, my, (w, h)).eval()
    x = torch.rand(2, 3, h, w)
    path = tmp_path / "rectify.onnx"
    torch.onnx.export(rect, (x,), str(path), dynamo=True, opset_version=18, external_data=False)
    session = make_session(path)
    for batch in (x, torch.rand(2, 3, h, w)):
        (out,) = session.run(None, {session.get_inputs()[0].name: batch.numpy()})
        np.testing.assert_allclose(out, rect(batch).numpy(), atol=1e-5)


@pytest.fixture(scope="module")
def real_set(shared_set):
    folder = shared_set("stereo", "opencv_stereo_chessboard")
    left = sorted(glob.glob(str(folder / "left*.jpg")))
    right = sorted(glob.glob(str(folder / "right*.jpg")))
    return left, right, calibrate_stereo(left, right, pattern=(9, 6), square_mm=1.0)


@pytest.mark.realdata
def test_real_corners_share_rows_after_rectification(real_set) -> None:
    left, right, calib = real_set
    rect = StereoRectifier.from_calibration(calib)
    lx, ly, rx, ry = calib.rectification_maps()
    dys, worst_img, remap_err = [], [], 0.0
    for i, (lp, rp) in enumerate(zip(left, right)):
        gl, gr = cv2.imread(lp, cv2.IMREAD_GRAYSCALE), cv2.imread(rp, cv2.IMREAD_GRAYSCALE)
        cl, cr = detect_chessboard(gl, (9, 6)), detect_chessboard(gr, (9, 6))
        # 1. The raw corners moved by the rectification itself (R1/P1, R2/P2): rows agree.
        ul = cv2.undistortPoints(cl[:, None], calib.K1, calib.D1, R=calib.R1, P=calib.P1)[:, 0]
        ur = cv2.undistortPoints(cr[:, None], calib.K2, calib.D2, R=calib.R2, P=calib.P2)[:, 0]
        if np.dot(ul[-1] - ul[0], ur[-1] - ur[0]) < 0:
            ur = ur[::-1]
        dys.append(np.abs(ul[:, 1] - ur[:, 1]))
        if i % 2:
            continue  # re-detection is slow: half of the views suffice
        # 2. Corners detected again in the views rectified by the torch module: rows agree.
        tl = torch.from_numpy(gl.astype(np.float32) / 255)[None, None]
        tr = torch.from_numpy(gr.astype(np.float32) / 255)[None, None]
        ol, or_ = rect(tl, tr)
        ref = cv2.remap(gl.astype(np.float32) / 255, lx, ly, cv2.INTER_LINEAR)
        valid = rect.left.valid_mask().numpy()
        remap_err = max(remap_err, float(np.abs(ol[0, 0].numpy() - ref)[valid].max()))
        to_u8 = lambda t: np.clip(np.rint(t[0, 0].numpy() * 255), 0, 255).astype(np.uint8)  # noqa: E731
        dl, dr = detect_chessboard(to_u8(ol), (9, 6)), detect_chessboard(to_u8(or_), (9, 6))
        if dl is not None and dr is not None:
            if np.dot(dl[-1] - dl[0], dr[-1] - dr[0]) < 0:
                dr = dr[::-1]
            worst_img.append(float(np.abs(dl[:, 1] - dr[:, 1]).mean()))
    dy = np.concatenate(dys)
    p99 = float(np.percentile(dy, 99))
    print(
        f"\nrows: undistortPoints |dy| mean {dy.mean():.3f}, 99th pct {p99:.3f}, max {dy.max():.3f} px; "
        f"re-detected mean |dy| per view max {max(worst_img):.3f} px over {len(worst_img)} views; "
        f"remap parity {remap_err:.2e}"
    )
    # A few corners are much noisier than the rest, so the bound is on the 99th percentile.
    assert dy.mean() < 0.2 and p99 < 0.5
    assert len(worst_img) >= 6 and max(worst_img) < 0.5
    assert remap_err < 1e-3


@pytest.mark.realdata
def test_size_and_shape_errors(real_set) -> None:
    calib: StereoCalibration = real_set[2]
    rect = StereoRectifier.from_calibration(calib)
    with pytest.raises(CalibrationError, match="made for 640x480"):
        rect.left(torch.rand(1, 1, 960, 1280))
    with pytest.raises(InputError, match="differ in shape"):
        rect(torch.rand(1, 1, 480, 640), torch.rand(1, 1, 480, 600))
    with pytest.raises(InputError):
        rect.left(torch.zeros(480, 640))


def test_row_misalignment_on_a_rendered_pair() -> None:
    """On a synthetic pair of the ideal rig (rows agree exactly), the feature matches give 0 px of
    row offset and the scene's positive disparity; the right view 5 rows lower gives 5 px, and
    swapped views a negative disparity (the same as the real-data test, without the data)."""
    from litchi_torch.data.synthetic import render_scene

    scene = render_scene(seed=3, condition="SFP")
    dy, d = row_misalignment(scene.left, scene.right)
    assert dy == pytest.approx(0.0, abs=0.25) and d > 10
    assert row_misalignment(scene.left, np.roll(scene.right, 5, axis=0))[0] == pytest.approx(5.0, abs=0.25)
    assert row_misalignment(scene.right, scene.left)[1] == pytest.approx(-d, abs=0.5)
    assert check_row_alignment(scene.left, scene.right, max_error_px=1.0) < 0.25
    with pytest.raises(CalibrationError, match="rows of the two views differ"):
        check_row_alignment(scene.left, np.roll(scene.right, 5, axis=0), max_error_px=1.0)
    assert (
        row_misalignment(np.full((120, 160), 128, np.uint8), np.full((120, 160), 128, np.uint8)) is None
    )  # no texture


@pytest.mark.realdata
def test_row_alignment_check(shared_set) -> None:
    folder = shared_set("stereo", "middlebury2003_cones")
    left = cv2.imread(str(folder / "im2.png"), cv2.IMREAD_GRAYSCALE)
    right = cv2.imread(str(folder / "im6.png"), cv2.IMREAD_GRAYSCALE)
    assert check_row_alignment(left, right, max_error_px=1.0) < 0.5  # a rectified pair
    # The pair a wrong calibration gives: the right view rotated by 2 degrees.
    rot = cv2.getRotationMatrix2D((right.shape[1] / 2, right.shape[0] / 2), 2.0, 1.0)
    tilted = cv2.warpAffine(right, rot, right.shape[::-1])
    with pytest.raises(CalibrationError, match="rows of the two views differ"):
        check_row_alignment(left, tilted, max_error_px=1.0)
    with pytest.raises(CalibrationError, match="swapped"):
        check_row_alignment(right, left, max_error_px=1.0)
    with pytest.raises(InputError, match="differ in size"):
        check_row_alignment(left, right[:, :-1], max_error_px=1.0)
