"""Stereo calibration: real OpenCV sample set, rendered boards with exact truth, the YAML record, errors."""

from __future__ import annotations

import glob

import cv2
import numpy as np
import pytest
import yaml

from litchi_torch.cli import main
from litchi_torch.errors import CalibrationError, InputError
from litchi_torch.stereo.calibration import StereoCalibration, rectification_q
from litchi_torch.stereo.calibration_fit import calibrate_stereo

# ---------------------------------------------------------------------------------- rendered boards
F_TRUE, B_TRUE, SIZE = 800.0, 200.0, (640, 480)
K_TRUE = np.array([[F_TRUE, 0, 319.5], [0, F_TRUE, 239.5], [0, 0, 1.0]])
PATTERN, SQUARE = (11, 8), 25.0


def _project(pts: np.ndarray, rvec: np.ndarray, tvec: np.ndarray, k: np.ndarray) -> np.ndarray:
    p, _ = cv2.projectPoints(np.asarray(pts, np.float64).reshape(-1, 1, 3), rvec, tvec, k, np.zeros(5))
    return p.reshape(-1, 2)


def _board_inside(rvec: np.ndarray, tvec: np.ndarray) -> bool:
    """The board with a 2.5-square margin projects inside both images."""
    m = 2.5 * SQUARE
    cx, cy = (PATTERN[0] - 1) * SQUARE, (PATTERN[1] - 1) * SQUARE
    outline = [[-m, -m, 0], [cx + m, -m, 0], [cx + m, cy + m, 0], [-m, cy + m, 0]]
    for offset in (np.zeros(3), np.array([-B_TRUE, 0, 0])):
        p = _project(outline, rvec, tvec + offset, K_TRUE)
        if p.min() < 0 or (p[:, 0] > SIZE[0] - 1).any() or (p[:, 1] > SIZE[1] - 1).any():
            return False
    return True


def _render_view(rvec: np.ndarray, tvec: np.ndarray, ss: int = 4) -> np.ndarray:
    """An ideal chessboard (white margin, black squares) rendered at ss x and area-averaged down."""
    cols, rows = PATTERN
    xs, ys = (np.arange(cols + 2) - 1) * SQUARE, (np.arange(rows + 2) - 1) * SQUARE
    img = np.full((SIZE[1] * ss, SIZE[0] * ss), 90, np.uint8)

    def poly(pts: list[list[float]]) -> np.ndarray:
        # Pixel-centre convention under a resize by ss: x_ss = ss * x + (ss - 1) / 2; 4 fractional bits.
        p = _project(pts, rvec, tvec, K_TRUE) * ss + 0.5 * (ss - 1)
        return np.round(p * 16).astype(np.int32)

    m = 1.5 * SQUARE
    x0, y0, x1, y1 = xs[0] - m, ys[0] - m, xs[-1] + m, ys[-1] + m
    margin = [[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]]
    cv2.fillConvexPoly(img, poly(margin), 235, cv2.LINE_AA, 4)
    for i in range(cols + 1):
        for j in range(rows + 1):
            if (i + j) % 2 == 0:
                sq = [[xs[i], ys[j], 0], [xs[i + 1], ys[j], 0], [xs[i + 1], ys[j + 1], 0], [xs[i], ys[j + 1], 0]]
                cv2.fillConvexPoly(img, poly(sq), 20, cv2.LINE_AA, 4)
    return cv2.resize(img, SIZE, interpolation=cv2.INTER_AREA)


def render_board_pairs(n: int, seed: int = 0) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """n views of an 11x8 board by a rig of f = 800 px, B = 200 mm (right camera at +x)."""
    rng = np.random.default_rng(seed)
    left, right = [], []
    centre = np.array([(PATTERN[0] - 1) * SQUARE / 2, (PATTERN[1] - 1) * SQUARE / 2, 0.0])
    while len(left) < n:
        rvec = np.array([rng.uniform(-0.45, 0.45), rng.uniform(-0.45, 0.45), rng.uniform(-0.25, 0.25)])
        rot, _ = cv2.Rodrigues(rvec)
        target = np.array([B_TRUE / 2 + rng.uniform(-60, 60), rng.uniform(-50, 50), rng.uniform(550, 800)])
        tvec = target - rot @ centre
        if _board_inside(rvec, tvec):
            left.append(_render_view(rvec, tvec))
            right.append(_render_view(rvec, tvec + np.array([-B_TRUE, 0, 0])))
    return left, right


@pytest.fixture(scope="module")
def boards() -> tuple[list[np.ndarray], list[np.ndarray]]:
    return render_board_pairs(15)


@pytest.fixture(scope="module")
def synthetic_calib(boards) -> StereoCalibration:
    return calibrate_stereo(*boards, pattern=PATTERN, square_mm=SQUARE)


# ------------------------------------------------------------------------------------ real sample set
@pytest.fixture(scope="module")
def chessboard_dir(shared_set):
    return shared_set("stereo", "opencv_stereo_chessboard")


@pytest.fixture(scope="module")
def real_calib(chessboard_dir) -> StereoCalibration:
    left = sorted(glob.glob(str(chessboard_dir / "left*.jpg")))
    right = sorted(glob.glob(str(chessboard_dir / "right*.jpg")))
    return calibrate_stereo(left, right, pattern=(9, 6), square_mm=1.0)


@pytest.mark.realdata
def test_real_sample_set_matches_reference(real_calib: StereoCalibration) -> None:
    c = real_calib
    # MANIFEST reference (OpenCV's stereo_calib on the same files): fx ~ 534.0, |T| ~ 3.343 squares.
    assert len(c.views_used) == 13 and c.views_skipped == []
    assert c.rms_stereo < 0.5 and c.rms_left < 0.5 and c.rms_right < 0.5
    assert c.K1[0, 0] == pytest.approx(534.0, rel=0.01)
    assert c.K2[0, 0] == pytest.approx(534.0, rel=0.01)
    assert np.linalg.norm(c.T) == pytest.approx(3.343, rel=0.015)
    assert c.T[0] < 0 and c.baseline_mm == pytest.approx(np.linalg.norm(c.T), rel=1e-6)
    assert np.abs(c.R - np.eye(3)).max() < 0.02
    assert len(c.per_view_errors) == 13 and all(e["left"] < 1 and e["right"] < 1 for e in c.per_view_errors)
    print(
        f"\nreal set: RMS L/R/stereo {c.rms_left:.3f}/{c.rms_right:.3f}/{c.rms_stereo:.3f} px, "
        f"fx {c.K1[0, 0]:.1f}/{c.K2[0, 0]:.1f}, |T| {np.linalg.norm(c.T):.4f}"
    )


@pytest.mark.realdata
def test_real_q_matches_opencv(real_calib: StereoCalibration) -> None:
    c = real_calib
    _, _, p1, p2, q, _, _ = cv2.stereoRectify(
        c.K1, c.D1, c.K2, c.D2, c.image_size, c.R, c.T.reshape(3, 1), flags=cv2.CALIB_ZERO_DISPARITY, alpha=0
    )
    np.testing.assert_allclose(c.P1, p1, atol=1e-9)
    np.testing.assert_allclose(c.Q, q, atol=1e-9)
    np.testing.assert_allclose(rectification_q(p1, p2), q, atol=1e-9)


def test_synthetic_focal_and_baseline_within_half_percent(synthetic_calib: StereoCalibration) -> None:
    c = synthetic_calib
    assert c.views_skipped == [] and len(c.views_used) == 15
    for f in (c.K1[0, 0], c.K1[1, 1], c.K2[0, 0], c.K2[1, 1]):
        assert abs(f - F_TRUE) / F_TRUE < 0.005
    assert abs(np.linalg.norm(c.T) - B_TRUE) / B_TRUE < 0.005
    assert abs(c.baseline_mm - B_TRUE) / B_TRUE < 0.005
    assert np.abs(c.R - np.eye(3)).max() < 2e-3
    assert np.abs(c.K1[:2, 2] - K_TRUE[:2, 2]).max() < 2.0
    assert c.rms_stereo < 0.2
    print(
        f"\nsynthetic: f error {100 * (c.K1[0, 0] / F_TRUE - 1):+.3f}%, "
        f"baseline error {100 * (c.baseline_mm / B_TRUE - 1):+.3f}%, RMS {c.rms_stereo:.3f} px"
    )


def test_views_without_board_are_listed(boards) -> None:
    left, right = list(boards[0][:4]), list(boards[1][:4])
    blank = np.full_like(left[0], 128)
    left.append(blank)
    right.append(right[0])
    c = calibrate_stereo(left, right, pattern=PATTERN, square_mm=SQUARE)
    assert c.views_used == ["pair00", "pair01", "pair02", "pair03"]
    assert c.views_skipped == [{"view": "pair04", "reason": "no 11x8 board found in the left view"}]


def test_calibration_errors(boards) -> None:
    left, right = boards
    with pytest.raises(CalibrationError, match="only 2 of 2 pairs"):
        calibrate_stereo(left[:2], right[:2], pattern=PATTERN, square_mm=SQUARE)
    with pytest.raises(CalibrationError, match="3 left and 2 right"):
        calibrate_stereo(left[:3], right[:2], pattern=PATTERN, square_mm=SQUARE)
    with pytest.raises(CalibrationError, match="same resolution"):
        calibrate_stereo(left[:3], [right[0], right[1], right[2][:240, :320]], pattern=PATTERN, square_mm=SQUARE)
    with pytest.raises(CalibrationError, match="swap --left and --right"):
        calibrate_stereo(right[:5], left[:5], pattern=PATTERN, square_mm=SQUARE)
    with pytest.raises(CalibrationError, match="only 0 of 1 pairs"):  # wrong pattern: it counts inner corners
        calibrate_stereo(left[:1], right[:1], pattern=(12, 9), square_mm=SQUARE)
    with pytest.raises(InputError):
        calibrate_stereo(left[:3], right[:3], pattern=PATTERN, square_mm=-1)


def test_save_load_roundtrip_and_sizes(synthetic_calib: StereoCalibration, tmp_path) -> None:
    c = synthetic_calib
    path = tmp_path / "calib.yaml"
    c.save(path)
    d = StereoCalibration.load(path)
    for name in ("K1", "D1", "K2", "D2", "R", "T", "E", "F", "R1", "R2", "P1", "P2", "Q"):
        np.testing.assert_array_equal(getattr(d, name), getattr(c, name))
    assert d.image_size == c.image_size and d.views_used == c.views_used and d.rms_stereo == c.rms_stereo
    d.check_image_size(640, 480)
    with pytest.raises(CalibrationError, match="made for 640x480"):
        d.check_image_size(1280, 960)
    with pytest.raises(CalibrationError, match="aspect ratio"):
        d.for_size(640, 360)


def test_scaled_calibration_is_the_same_rig(synthetic_calib: StereoCalibration) -> None:
    c = synthetic_calib
    big = c.for_size(1280, 960)
    assert big.image_size == (1280, 960)
    assert big.focal_px == pytest.approx(2 * c.focal_px) and big.baseline_mm == pytest.approx(c.baseline_mm)
    # A rectified pixel x at 640 px is at 2x + 0.5 at 1280 px (pixel centres): the same 3-D point.
    u, v, d = 400.0, 250.0, 150.0
    small_xyz = c.Q @ [u, v, d, 1.0]
    big_xyz = big.Q @ [2 * u + 0.5, 2 * v + 0.5, 2 * d, 1.0]
    np.testing.assert_allclose(small_xyz[:3] / small_xyz[3], big_xyz[:3] / big_xyz[3], rtol=1e-9)
    # The scaled F is still the epipolar geometry: x2^T F x1 = 0 for corresponding raw points.
    pts = np.array([[100.0, 120.0, 700.0], [-50.0, 30.0, 900.0], [80.0, -60.0, 1200.0]])
    for k in (c, big):
        x1 = _project(pts, np.zeros(3), np.zeros(3), k.K1)
        x2 = _project(pts, cv2.Rodrigues(k.R)[0].ravel(), k.T, k.K2)
        h1, h2 = np.c_[x1, np.ones(3)], np.c_[x2, np.ones(3)]
        resid = np.abs(np.einsum("ni,ij,nj->n", h2, k.F, h1)) / np.linalg.norm(k.F[:2] @ h1.T, axis=0)
        assert resid.max() < 1e-6  # distance to the epipolar line (px)
    # Maps at the scaled size agree with the full-size maps resampled (same geometry).
    # cv2.resize maps small pixel centres to big ones (x_big = 2 x_small + 0.5), as scaled() assumes.
    lx_small, ly_small = c.rectification_maps()[:2]
    lx_big, ly_big = big.rectification_maps()[:2]
    up_x = cv2.resize(2 * lx_small + 0.5, (1280, 960), interpolation=cv2.INTER_LINEAR)
    up_y = cv2.resize(2 * ly_small + 0.5, (1280, 960), interpolation=cv2.INTER_LINEAR)
    assert np.abs(up_x - lx_big)[20:-20, 20:-20].max() < 0.02
    assert np.abs(up_y - ly_big)[20:-20, 20:-20].max() < 0.02


@pytest.mark.parametrize(
    "edit, message",
    [
        ("K1: [[oops", "not valid YAML"),
        ("format: other", "not a litchi calibration"),
        ("drop Q", "lacks Q"),
        ("P1: [[1, 2], [3, 4]]", "must have shape"),
        ("R: [[1, 0, 0], [0, 2, 0], [0, 0, 1]]", "not a rotation"),
        ("R1: [[1, 0, 0], [0, 0, 1], [0, 1, 0]]", "not a rotation"),
        ("T: [a, b, c]", "not a numeric matrix"),
        ("image_size: 640", "image_size"),
        ("P2row", "share image rows"),
        ("Qedit", "Q does not agree"),
    ],
)
def test_corrupt_yaml_gives_calibration_error(synthetic_calib: StereoCalibration, tmp_path, edit, message) -> None:
    data = synthetic_calib.to_dict()
    if edit == "drop Q":
        del data["Q"]
    elif edit == "P2row":
        data["P2"][1][3] = 25.0  # a vertical offset between the rectified cameras
    elif edit == "Qedit":
        data["Q"][2][3] *= 1.1
    else:
        key, value = edit.split(": ", 1)
        data[key] = yaml.safe_load(value) if key != "K1" else None
    path = tmp_path / "bad.yaml"
    path.write_text("K1: [[oops\n" if edit.startswith("K1") else yaml.safe_dump(data))
    with pytest.raises(CalibrationError, match=message) as exc:
        StereoCalibration.load(path)
    assert "\n" not in str(exc.value)


def test_missing_file() -> None:
    with pytest.raises(CalibrationError, match="file not found"):
        StereoCalibration.load("/nonexistent/calib.yaml")


# ------------------------------------------------------------------------------------------------ CLI
@pytest.fixture(scope="module")
def board_files(boards, tmp_path_factory):
    folder = tmp_path_factory.mktemp("boards")
    for i, (a, b) in enumerate(zip(*boards)):
        if i < 6:
            cv2.imwrite(str(folder / f"left{i:02d}.png"), a)
            cv2.imwrite(str(folder / f"right{i:02d}.png"), b)
    return folder


def test_cli_calibrate_writes_yaml(board_files, tmp_path, capsys) -> None:
    out = tmp_path / "calib.yaml"
    rc = main(
        [
            "calibrate",
            "--left",
            str(board_files / "left*.png"),
            "--right",
            str(board_files / "right*.png"),
            "--pattern",
            "11x8",
            "--square-mm",
            "25",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    c = StereoCalibration.load(out)
    assert len(c.views_used) == 6 and c.image_size == SIZE
    assert abs(c.baseline_mm - B_TRUE) / B_TRUE < 0.01
    assert "calibrated 6 of 6 pairs" in capsys.readouterr().out


@pytest.mark.parametrize(
    "left, right, extra, message",
    [
        ("left*.png", "nothing*.png", [], "matches no files"),
        ("left*.png", "right0[0-4].png", [], "matches 6 files but --right matches 5"),
        ("left0[01].png", "right0[01].png", [], "only 2 of 2 pairs"),
        ("left0[0-2].png", "right0[0-2].png", ["--min-views", "4"], "need at least 4"),
    ],
)
def test_cli_calibrate_errors(board_files, tmp_path, capsys, left, right, extra, message) -> None:
    rc = main(
        [
            "calibrate",
            "--left",
            str(board_files / left),
            "--right",
            str(board_files / right),
            "--out",
            str(tmp_path / "c.yaml"),
            *extra,
        ]
    )
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and message in err and err.startswith("litchi calibrate: error:")
    assert not (tmp_path / "c.yaml").exists()


def test_project_board_renderer_focal_and_baseline_within_half_percent() -> None:
    """The same check on the boards of the project's synthetic rig (litchi_torch.data.synthetic)."""
    from litchi_torch.config import load_config
    from litchi_torch.data.synthetic.boards import render_boards

    cfg = load_config()
    pairs, _, rig = render_boards(cfg, (640, 480), seed=0)
    c = calibrate_stereo(
        [p[0] for p in pairs],
        [p[1] for p in pairs],
        tuple(cfg.stereo.calibration.board_pattern),
        cfg.stereo.calibration.square_mm,
    )
    assert c.views_skipped == []
    for f in (c.K1[0, 0], c.K1[1, 1], c.K2[0, 0], c.K2[1, 1], c.focal_px):
        assert abs(f / rig.focal_px - 1) < 0.005
    assert abs(c.baseline_mm / rig.baseline_mm - 1) < 0.005


def test_a_rig_not_side_by_side_names_the_pattern_and_pairing(boards, monkeypatch) -> None:
    """A fit whose right camera is above the left (a wrong pattern or pairing gives such fits)."""
    import litchi_torch.stereo.calibration_fit as fit

    real = fit._fit_rig

    def vertical(*args):
        out = list(real(*args))
        out[8] = np.array([[0.0], [-60.0], [0.0]])  # T: the right camera above the left
        return tuple(out)

    monkeypatch.setattr(fit, "_fit_rig", vertical)
    left, right = boards
    cols, rows = PATTERN
    with pytest.raises(CalibrationError, match=rf"not side by side .*pattern {cols}x{rows} .*pair up in sorted order"):
        calibrate_stereo(left[:5], right[:5], pattern=PATTERN, square_mm=SQUARE)


@pytest.mark.parametrize(
    "t, message",
    [
        ([0.0, 0.0, 0.0], r"the rig's T \(the right camera's position\) is zero"),
        ([float("nan"), 0.0, 0.0], "the rig's T holds NaN or infinite values"),
    ],
)
def test_a_rig_without_a_baseline_says_so(t, message, tmp_path) -> None:
    """Not OpenCV's two-line assertion from stereoRectify: one line that names the value."""
    from litchi_torch.io import write_yaml
    from litchi_torch.runtime.pipeline import load_calibration

    k = [[800.0, 0.0, 319.5], [0.0, 800.0, 239.5], [0.0, 0.0, 1.0]]
    rig = {
        "K1": k,
        "D1": [0.0] * 5,
        "K2": k,
        "D2": [0.0] * 5,
        "R": np.eye(3).tolist(),
        "T": t,
        "image_size": [640, 480],
    }
    write_yaml(tmp_path / "rig.yaml", rig)
    with pytest.raises(CalibrationError, match=message) as err:
        load_calibration(tmp_path / "rig.yaml")
    assert "\n" not in str(err.value) and "OpenCV" not in str(err.value)


def test_a_swapped_calibration_says_to_recalibrate(synthetic_calib: StereoCalibration) -> None:
    """`locate` has no --left/--right: the message names what to re-run."""
    data = synthetic_calib.to_dict()
    data["P2"] = np.array(data["P2"], dtype=float)
    data["P2"][0, 3] *= -1
    data["P2"] = data["P2"].tolist()
    with pytest.raises(CalibrationError, match=r"re-run `litchi calibrate` with the --left and --right views swapped"):
        StereoCalibration.from_dict(data)
