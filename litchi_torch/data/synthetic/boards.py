"""Calibration boards seen by the synthetic rig (section 2.1): an 11x8 inner-corner chessboard in 15 poses.

Each pose is a random tilt, turn and distance at which every corner, plus a margin, is inside both
images. Pixels are ray-cast against the board plane (lens distortion included, through
:meth:`StereoRig.rays`) and the checker is box-filtered analytically over each pixel's footprint, so
corners are anti-aliased and sub-pixel exact without supersampling.

Object points follow OpenCV: inner corner ``(i, j)`` is at ``(i * square_mm, j * square_mm, 0)`` in the
board frame, ``i < cols``, ``j < rows``; a board pose maps board to left camera frame,
``X_left = R_board @ X_board + t_board``.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from litchi_torch.config import Config
from litchi_torch.data.synthetic.render import finish
from litchi_torch.data.synthetic.rig import StereoRig, make_rig
from litchi_torch.io import write_image, write_yaml

__all__ = ["board_object_points", "sample_board_poses", "render_board", "render_boards", "write_boards"]


def board_object_points(cfg: Config) -> np.ndarray:
    """Inner corners in the board frame, row by row as OpenCV orders them: ``(cols * rows, 3)`` mm."""
    cols, rows = cfg.stereo.calibration.board_pattern
    sq = cfg.stereo.calibration.square_mm
    j, i = np.mgrid[0:rows, 0:cols]
    return np.stack([i.ravel() * sq, j.ravel() * sq, np.zeros(i.size)], -1).astype(np.float64)


def _board_outline(cfg: Config) -> np.ndarray:
    """Corners of the whole board (the checker plus a one-square white border): ``(4, 3)`` mm."""
    cols, rows = cfg.stereo.calibration.board_pattern
    sq = cfg.stereo.calibration.square_mm
    x0, y0, x1, y1 = -2 * sq, -2 * sq, (cols + 1) * sq, (rows + 1) * sq
    return np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]], float)


def sample_board_poses(cfg: Config, rig: StereoRig, rng: np.random.Generator) -> list[tuple[np.ndarray, np.ndarray]]:
    """``synthetic.board_views`` poses ``(R (3,3), t (3,))`` with the whole board inside both images."""
    cols, rows = cfg.stereo.calibration.board_pattern
    sq = cfg.stereo.calibration.square_mm
    centre = np.array([(cols - 1) * sq / 2, (rows - 1) * sq / 2, 0.0])
    outline = _board_outline(cfg)
    w, h = rig.size
    # nearest distance at which the board (plus a margin for tilt) fits into the views' overlap
    z_near = 1.15 * rig.focal_px * ((cols + 3) * sq + rig.baseline_mm) / (w - 16)
    poses = []
    while len(poses) < cfg.synthetic.board_views:
        angles = np.radians([rng.uniform(-25, 25), rng.uniform(-25, 25), rng.uniform(-12, 12)])
        rot, _ = cv2.Rodrigues(angles)
        z = rng.uniform(z_near, z_near * 1.4)
        mid = rig.baseline_mm / 2
        target = np.array(
            [
                mid + rng.uniform(-0.12, 0.12) * z * w / rig.focal_px * 0.25,
                rng.uniform(-0.1, 0.1) * z * h / rig.focal_px,
                z,
            ]
        )
        t = target - rot @ centre
        pts = outline @ rot.T + t
        ok = True
        for view in ("left", "right"):
            uv = rig.project(pts, view)
            ok &= bool(np.all((uv >= 8) & (uv <= np.array([w - 9, h - 9]))))
        if ok:
            poses.append((rot, t))
    return poses


def _filtered_square_wave(x: np.ndarray, width: np.ndarray) -> np.ndarray:
    """Box filter of width ``width`` of the +-1 square wave with period 2 (+1 on [0, 1)), at ``x``."""

    def integral(v):  # antiderivative: a triangle wave
        return 1.0 - np.abs(np.mod(v, 2.0) - 1.0)

    width = np.maximum(width, 1e-6)
    return (integral(x + width / 2) - integral(x - width / 2)) / width


def render_board(cfg: Config, rig: StereoRig, view: str, rot: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Float display RGB ``(H, W, 3)`` in [0, 1] of the board in pose ``(rot, t)`` seen by ``view``."""
    sq = cfg.stereo.calibration.square_mm
    cols, rows = cfg.stereo.calibration.board_pattern
    o, d = rig.rays(view)
    n = rot[:, 2]
    denom = d @ n
    dist = ((t - o) @ n) / np.where(np.abs(denom) > 1e-9, denom, 1e-9)
    p = o + dist[..., None] * d - t
    bx, by = p @ rot[:, 0] / sq, p @ rot[:, 1] / sq  # board coordinates in squares
    # footprint of a pixel in board squares (sum of the derivatives along the two image axes)
    wx = np.abs(np.gradient(bx, axis=1)) + np.abs(np.gradient(bx, axis=0))
    wy = np.abs(np.gradient(by, axis=1)) + np.abs(np.gradient(by, axis=0))
    checker = 0.5 + 0.5 * _filtered_square_wave(bx + 1.0, wx) * _filtered_square_wave(by + 1.0, wy)
    inside_x = np.clip((np.minimum(bx + 1, cols - bx) / np.maximum(wx, 1e-6)) + 0.5, 0, 1)
    inside_y = np.clip((np.minimum(by + 1, rows - by) / np.maximum(wy, 1e-6)) + 0.5, 0, 1)
    pattern = inside_x * inside_y
    board = np.clip((np.minimum(bx + 2, cols + 1 - bx) / np.maximum(wx, 1e-6)) + 0.5, 0, 1) * np.clip(
        (np.minimum(by + 2, rows + 1 - by) / np.maximum(wy, 1e-6)) + 0.5, 0, 1
    )
    board *= dist > 0
    # the first square (around corner (-1, -1)) is black: checker is 1 there
    value = 0.85 - 0.78 * checker * pattern
    shade = 0.9 + 0.1 * (1 - np.abs(bx - cols / 2) / cols)  # a light fall-off across the board
    wall = 0.35 + 0.1 * np.linspace(0, 1, bx.shape[0])[:, None]  # a plain wall behind, lighter below
    grey = board * value * shade + (1 - board) * wall
    return np.repeat(grey[..., None], 3, -1) * np.array([1.0, 0.98, 0.95])


def render_boards(cfg: Config, size: tuple[int, int] = (640, 480), seed: int = 0):
    """Render the calibration pairs.

    Returns:
        ``(pairs, poses, rig)``: ``pairs`` a list of ``(left, right)`` uint8 RGB images, ``poses`` the
        board poses ``(R, t)`` in the left frame, and the true rig.
    """
    rig = make_rig(cfg, size)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xB0A4D]))
    poses = sample_board_poses(cfg, rig, rng)
    blur = cfg.synthetic.blur_sigma_px * size[0] / 640.0
    pairs = [
        tuple(finish(render_board(cfg, rig, v, r, t), blur, cfg.synthetic.noise_std, rng) for v in ("left", "right"))
        for r, t in poses
    ]
    return pairs, poses, rig


def write_boards(out_dir: str | Path, cfg: Config, size: tuple[int, int] = (640, 480), seed: int = 0) -> Path:
    """Write ``left_NN.png`` / ``right_NN.png``, ``calibration_true.yaml`` and ``boards.yaml`` (pattern,
    square size and the true pose of every view) into ``out_dir``; returns ``out_dir``."""
    out = Path(out_dir)
    pairs, poses, rig = render_boards(cfg, size, seed)
    for k, (left, right) in enumerate(pairs):
        write_image(out / f"left_{k:02d}.png", left)
        write_image(out / f"right_{k:02d}.png", right)
    write_yaml(out / "calibration_true.yaml", rig.to_dict())
    write_yaml(
        out / "boards.yaml",
        {
            "pattern": list(cfg.stereo.calibration.board_pattern),
            "square_mm": cfg.stereo.calibration.square_mm,
            "object_points": "inner corner (i, j) at (i * square_mm, j * square_mm, 0); X_left = R @ X_board + t",
            "poses": [{"R": r.tolist(), "t": t.tolist()} for r, t in poses],
        },
    )
    return out
