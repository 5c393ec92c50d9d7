"""Table 2 bookkeeping: which matched positions are right."""

from __future__ import annotations

import numpy as np
import pytest

from litchi_torch.data.annotations import Sample
from litchi_torch.errors import DataError, InputError
from litchi_torch.evaluation.stereo_eval import _right_positions, stereo_scenes
from litchi_torch.stereo.matching import MatchResult


def _match(left, right=None):
    status = "matched" if right is not None else "rejected"
    return MatchResult(left_box=left, status=status, reason="test", right_box=right)


def test_right_positions_count_untested_clusters_and_never_false_detections() -> None:
    """A match is a right position when its right box lies on the true right box of the cluster
    its left box detects, tested or not; a false detection's match never is."""
    clusters = [  # at scale 1; the second is hidden in one view (not tested), still a true cluster
        {"box_left": [100, 100, 140, 140], "box_right": [60, 100, 100, 140]},
        {"box_left": [200, 50, 240, 90], "box_right": [150, 50, 190, 90]},
    ]
    det = np.array([[101, 100, 141, 140], [200, 52, 240, 92], [400, 300, 430, 330], [100, 102, 140, 142]], float)
    matches = [
        _match(tuple(det[0]), (61, 100, 101, 140)),  # right
        _match(tuple(det[1]), (150, 52, 190, 92)),  # right, on the untested cluster
        _match(tuple(det[2]), (350, 300, 380, 330)),  # a false detection
        _match(tuple(det[3]), (61, 102, 101, 142)),  # a second box on cluster 0: one-to-one, not counted
    ]
    assert _right_positions(matches, det, clusters, 1.0) == 2
    # A match 30 px off the true right box is not right; an unmatched box counts nothing.
    matches[0] = _match(tuple(det[0]), (31, 100, 71, 140))
    matches[1] = _match(tuple(det[1]))
    assert _right_positions(matches, det, clusters, 1.0) == 0
    # The truth is in input pixels: boxes at half size meet it through the scale.
    half = [_match(tuple(det[0] / 2), (30.5, 50, 50.5, 70))]
    assert _right_positions(half, det[:1] / 2, clusters, 0.5) == 1
    assert _right_positions([], np.zeros((0, 4)), clusters, 1.0) == 0


def test_stereo_scenes_are_those_with_a_right_view_and_a_calibration(tmp_path) -> None:
    """Table 2 runs on synthetic stereo scenes only; data without any, or a set that lost its
    calibration, is refused before any work."""
    scene = tmp_path / "set" / "scenes" / "0000"
    scene.mkdir(parents=True)
    for name in ("left.png", "right.png"):
        (scene / name).write_bytes(b"")
    photo = Sample(image_path=tmp_path / "photo.jpg")
    stereo = Sample(image_path=scene / "left.png", condition="SFP")
    with pytest.raises(InputError, match="--stereo needs synthetic stereo scenes"):
        stereo_scenes([photo, Sample(image_path=scene / "left.png")])  # no condition: not a scene
    with pytest.raises(DataError, match="set has stereo scenes but no calibration_true.yaml"):
        stereo_scenes([photo, stereo])
    (tmp_path / "set" / "calibration_true.yaml").write_text("{}")
    assert stereo_scenes([photo, stereo]) == [stereo]
