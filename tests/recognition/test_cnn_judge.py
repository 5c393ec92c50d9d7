"""The CNN judge of candidate circles: crops against a plain bilinear loop, the correction and its
inverse, the ONNX network against torch, the judge's file, and the fit on a problem with a known answer."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from litchi_torch.config import RecognitionConfig
from litchi_torch.errors import BundleError, InputError
from litchi_torch.recognition.judge import cnn as cnn_judge
from litchi_torch.recognition.judge.cnn import (
    CHANNELS,
    CROP,
    FLIPS,
    INPUT,
    OUTPUT,
    CnnJudge,
    box_circles,
    candidate_crops,
    circle_targets,
    grid_candidates,
    look_groups,
    refine_circles,
)
from litchi_torch.recognition.judge.files import JUDGE_FILE, JUDGE_MODEL_FILE, read_judge, write_judge
from litchi_torch.sessions import make_session
from litchi_torch.training.judge.cnn_net import (
    BLUR_SIGMA,
    COLOUR_JITTER,
    CnnJudgeEnsemble,
    CnnJudgeNet,
    _photometric,
    export_cnn_judge_net,
    fit_cnn_judge_net,
)


def _bilinear(image: np.ndarray, x: float, y: float) -> np.ndarray:
    """``image (H, W, C)`` at ``(x, y)`` (pixel centres at integers), 0 outside, one point at a time."""
    h, w = image.shape[:2]
    x0, y0 = math.floor(x), math.floor(y)
    out = np.zeros(image.shape[2])
    for dy in (0, 1):
        for dx in (0, 1):
            xi, yi = x0 + dx, y0 + dy
            weight = (1 - abs(x - xi)) * (1 - abs(y - yi))
            if 0 <= xi < w and 0 <= yi < h:
                out += weight * image[yi, xi]
    return out


def test_crops_against_a_plain_bilinear_loop() -> None:
    h, w = 50, 70
    yy, xx = np.mgrid[0:h, 0:w]
    rgb = np.clip(
        100 + 60 * np.sin(xx / 6.0)[..., None] + 40 * np.cos(yy / 5.0)[..., None] * [1, 0.5, -1], 0, 255
    ).astype(np.uint8)
    fruit_map = (0.5 + 0.5 * np.sin(xx / 7.0 + yy / 9.0)).astype(np.float32)
    xyr = np.array([[20.3, 25.7, 8.0], [3.0, 4.0, 6.5], [66.0, 45.5, 10.0]])  # the last two reach outside
    got = candidate_crops(rgb, fruit_map, xyr, size=16, context=1.5)
    assert CHANNELS == 5 and got.shape == (3, 5, 16, 16) and got.dtype == np.float32
    stack = np.dstack([rgb / 255.0, fruit_map, np.ones((h, w))])  # the extent: an image of ones
    for n, (x, y, r) in enumerate(xyr):
        s = 2 * 1.5 * r / 16
        for i in range(16):
            for j in range(16):
                want = _bilinear(stack, x + (j + 0.5 - 8) * s, y + (i + 0.5 - 8) * s)
                # cv2.remap interpolates at 1/32 px; these images change by < 0.05 per px.
                np.testing.assert_allclose(got[n, :, i, j], want, atol=4e-3)
    assert got[0, 4].min() == 1 and 0 < got[1, 4].mean() < 1 and got[2, 4, 0, 0] == 1 and got[2, 4, -1, -1] == 0
    # A judge written before the extent gets the same first four channels.
    np.testing.assert_array_equal(candidate_crops(rgb, fruit_map, xyr, size=16, context=1.5, channels=4), got[:, :4])
    assert candidate_crops(rgb, fruit_map, np.zeros((0, 3))).shape == (0, CHANNELS, CROP, CROP)
    # Over a thousand candidates are cropped in parts (cv2.remap's map size limit), with the same result.
    many = np.tile(xyr, (400, 1)) + np.repeat(np.arange(400.0), 3)[:, None] * [0.01, 0.01, 0]
    np.testing.assert_array_equal(
        candidate_crops(rgb, fruit_map, many)[-3:], candidate_crops(rgb, fruit_map, many[-3:])
    )
    with pytest.raises(InputError, match="uint8"):
        candidate_crops(rgb.astype(np.float32), fruit_map, xyr)
    with pytest.raises(InputError, match="channels, not 3"):
        candidate_crops(rgb, fruit_map, xyr, channels=3)


def test_grid_candidates_against_a_plain_loop() -> None:
    """Circles every ``stride`` px from half a stride in, kept where the union exceeds the threshold."""
    rng = np.random.default_rng(3)
    union = rng.random((47, 61)).astype(np.float32)
    got = grid_candidates(union, 9.0, 10.0, threshold=0.6)
    want = [
        (x, y, 9.0) for y in np.arange(5.0, 47, 10.0) for x in np.arange(5.0, 61, 10.0) if union[int(y), int(x)] > 0.6
    ]
    np.testing.assert_array_equal(got, np.array(want))
    assert len(grid_candidates(np.full((47, 61), 0.3), 9.0, 10.0, threshold=0.3)) == 0  # strictly above
    assert len(grid_candidates(np.full((47, 61), 0.2), 9.0, 10.0, threshold=0.1)) == 5 * 6
    with pytest.raises(InputError, match="positive radius and stride"):
        grid_candidates(union, 9.0, 0.0, threshold=0.5)


def test_correction_and_its_inverse() -> None:
    rng = np.random.default_rng(0)
    xyr = np.column_stack([rng.uniform(0, 100, 20), rng.uniform(0, 100, 20), rng.uniform(5, 30, 20)])
    boxes = np.column_stack([rng.uniform(0, 50, 20), rng.uniform(0, 50, 20)])
    boxes = np.column_stack([boxes, boxes + rng.uniform(10, 40, (20, 2))])
    targets = circle_targets(xyr, boxes)
    np.testing.assert_allclose(refine_circles(xyr, targets[:, :3]), box_circles(boxes), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(
        np.exp(targets[:, 3]), (boxes[:, 2] - boxes[:, 0]) / (boxes[:, 3] - boxes[:, 1]), rtol=1e-12
    )
    # A thin sliver's aspect is held at 4:1.
    np.testing.assert_allclose(
        circle_targets([[10, 10, 5]], [[0, 0, 100, 5], [0, 0, 5, 100]])[:, 3], [math.log(4), -math.log(4)]
    )
    np.testing.assert_allclose(box_circles([[10, 20, 30, 60]]), [[20, 40, 15]])  # radius (20 + 40) / 4
    np.testing.assert_allclose(refine_circles([[10, 10, 4]], [[0.5, -1, math.log(2)]]), [[12, 6, 8]])


def _cnn(tmp_path, net: CnnJudgeNet, threshold: float = 0.5) -> CnnJudge:
    """``net``'s cnn written into ``tmp_path`` and read back with the plain second look (no
    mirrors, sizes or groups), whose outputs are the torch network's."""
    write_judge(tmp_path, export_cnn_judge_net(net), threshold, {"images": 1})
    cnn = read_judge(tmp_path, flips=1, scales=(), group=0.0)
    assert isinstance(cnn, CnnJudge)
    return cnn


def test_onnx_judge_matches_the_torch_network_and_judges_twice(tmp_path) -> None:
    torch.manual_seed(0)
    net = CnnJudgeNet().eval()
    cnn = _cnn(tmp_path, net)
    assert cnn.threshold == 0.5 and cnn.summary == {"images": 1} and cnn.model == tmp_path / JUDGE_MODEL_FILE
    # Read without options, a judge takes the recogniser's default second look.
    rc = RecognitionConfig().judge
    default = read_judge(tmp_path)
    assert (
        (default.flips, default.scales, default.group)
        == (rc.flips, tuple(rc.scales), rc.group)
        == (4, (0.87, 1.15), 0.1)
    )
    rng = np.random.default_rng(1)
    for n in (1, 5):
        crops = rng.uniform(0, 1, (n, CHANNELS, CROP, CROP)).astype(np.float32)
        with torch.no_grad():
            want = net(torch.from_numpy(crops)).numpy()
        np.testing.assert_allclose(cnn.run(crops), want, atol=1e-5)
    work = rng.integers(0, 256, (60, 80, 3)).astype(np.uint8)
    fruit_map = rng.uniform(0, 1, (60, 80)).astype(np.float32)
    xyr = np.array([[30.0, 30.0, 10.0], [50.0, 20.0, 8.0], [10.0, 50.0, 12.0]])
    moved, p, aspect = cnn.judge(work, fruit_map, xyr)
    with torch.no_grad():
        first = net(torch.from_numpy(candidate_crops(work, fruit_map, xyr))).numpy()
        want_moved = refine_circles(xyr, first[:, 1:4])
        second = net(torch.from_numpy(candidate_crops(work, fruit_map, want_moved))).numpy()
    np.testing.assert_allclose(moved, refine_circles(want_moved, second[:, 1:4]), rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(p, 1 / (1 + np.exp(-second[:, 0])), atol=1e-5)
    np.testing.assert_allclose(aspect, np.exp(second[:, 4]), rtol=1e-4)  # the second look's
    for threshold in (0.0, 0.999):
        cnn.threshold = threshold
        chosen = cnn.select(work, fruit_map, xyr)
        keep = np.flatnonzero(p >= threshold)
        assert chosen.shape == (len(keep), 5)
        order = keep[np.argsort(-p[keep], kind="stable")]
        np.testing.assert_allclose(chosen[:, 3], p[order], atol=1e-9)
        np.testing.assert_allclose(chosen[:, 4], aspect[order], atol=1e-9)


@pytest.mark.parametrize("flips, scales", [(2, ()), (4, ()), (1, (0.8, 1.25)), (4, (0.87, 1.15))])
def test_second_look_averages_mirrors_and_sizes_against_a_plain_loop(tmp_path, monkeypatch, flips, scales) -> None:
    """Circles whose crop is above MIRROR_LOGIT get the mean of the network's outputs over the
    crop's mirror images (the mirrors' dx, left-right, and dy, up-down, negated back) and over
    crops of ``k`` times the radius (their circles, moved as they say, read back in the circle's
    radii); the others their own crop's outputs."""
    torch.manual_seed(0)
    net = CnnJudgeNet().eval()
    cnn = _cnn(tmp_path, net)
    cnn.flips, cnn.scales = flips, scales
    rng = np.random.default_rng(4)
    work, fruit_map = (
        rng.integers(0, 256, (80, 120, 3)).astype(np.uint8),
        rng.uniform(0, 1, (80, 120)).astype(np.float32),
    )
    work[:, :40] //= 5  # a darker part, other logits
    xyr = np.array(
        [
            [15.0, 20.0, 9.0],
            [20.0, 60.0, 12.0],
            [30.0, 40.0, 7.0],
            [70.0, 30.0, 10.0],
            [90.0, 55.0, 8.0],
            [105.0, 20.0, 11.0],
        ]
    )

    def run(circle: np.ndarray, up_down: bool = False, left_right: bool = False) -> np.ndarray:
        c = candidate_crops(work, fruit_map, circle[None])[0]
        c = c[:, ::-1] if up_down else c
        c = c[:, :, ::-1] if left_right else c
        with torch.no_grad():
            return net(torch.from_numpy(c.copy())[None]).numpy()[0].astype(np.float64)

    own = np.stack([run(c) for c in xyr])
    limit = float(np.median(own[:, 0]))
    monkeypatch.setattr(cnn_judge, "MIRROR_LOGIT", limit)
    want = own.copy()
    mirrors = {1: [], 2: [(False, True)], 4: [(False, True), (True, False), (True, True)]}[flips]
    for n, (x, y, r) in enumerate(xyr):
        if own[n, 0] <= limit:
            continue
        outs = [own[n]]
        for up_down, left_right in mirrors:
            o = run(xyr[n], up_down, left_right)
            o[1] *= -1 if left_right else 1
            o[2] *= -1 if up_down else 1
            outs.append(o)
        for k in scales:
            o = run(np.array([x, y, k * r]))
            cx, cy, cr = refine_circles(np.array([x, y, k * r]), o[1:4])[0]
            outs.append(np.array([o[0], (cx - x) / r, (cy - y) / r, math.log(cr / r), o[4]]))
        want[n] = np.mean(outs, 0)
    assert 0 < np.sum(own[:, 0] > limit) < len(xyr)
    np.testing.assert_allclose(cnn.second_look(work, fruit_map, xyr), want, atol=1e-5)
    assert sorted(FLIPS) == [1, 2, 4] and read_judge(tmp_path, flips=2, scales=(0.9,)).scales == (0.9,)
    with pytest.raises(InputError, match="mirror images"):
        CnnJudge(cnn.model, 0.5, cnn.sha256, flips=3)
    with pytest.raises(InputError, match="positive sizes"):
        CnnJudge(cnn.model, 0.5, cnn.sha256, scales=(1.1, 0.0))


def test_look_groups_against_a_plain_loop() -> None:
    rng = np.random.default_rng(7)
    base = np.column_stack([rng.uniform(0, 200, 40), rng.uniform(0, 200, 40), rng.uniform(5, 20, 40)])
    # Near copies of some circles: a candidate's first correction often lands on the same fruit.
    copies = base[rng.integers(0, 40, 60)] * (1 + rng.normal(0, 0.03, (60, 3)))
    xyr = np.vstack([base, copies])[rng.permutation(100)]
    want = []
    for i, (x, y, r) in enumerate(xyr):
        lead = i
        for j in range(i):
            if want[j] != j:
                continue  # a member of another group leads none
            xj, yj, rj = xyr[j]
            if math.hypot(x - xj, y - yj) < 0.1 * rj and abs(math.log(r / rj)) < 0.1:
                lead = j
                break
        want.append(lead)
    got = look_groups(xyr, 0.1)
    assert got.tolist() == want and 40 <= len(set(want)) < 100
    assert look_groups(xyr, 1e-9).tolist() == list(range(100))


def test_grouped_second_looks_are_each_groups_first(tmp_path) -> None:
    """``recognition.judge.group``: corrected circles near an earlier one take its second look and
    its final circle; each group's first is judged as without groups."""
    torch.manual_seed(0)
    net = CnnJudgeNet().eval()
    cnn = _cnn(tmp_path, net)
    cnn.flips, cnn.scales = 4, (0.87, 1.15)  # groups share the whole second look
    rng = np.random.default_rng(8)
    work, fruit_map = (
        rng.integers(0, 256, (80, 100, 3)).astype(np.uint8),
        rng.uniform(0, 1, (80, 100)).astype(np.float32),
    )
    base = np.column_stack([rng.uniform(15, 85, 12), rng.uniform(15, 65, 12), rng.uniform(6, 12, 12)])
    xyr = np.vstack([base, base[:6] + rng.normal(0, 0.05, (6, 3))])  # six candidates twice, nearly
    plain = cnn.judge(work, fruit_map, xyr)
    moved = refine_circles(xyr, cnn.run(cnn.crops(work, fruit_map, xyr))[:, 1:4])
    lead = look_groups(moved, 0.1)
    assert len(set(lead.tolist())) < len(xyr)
    grouped = dataclasses.replace(cnn, group=0.1)
    got = grouped.judge(work, fruit_map, xyr)
    firsts = np.unique(lead)
    second = cnn.second_look(work, fruit_map, moved[firsts])
    position = np.searchsorted(firsts, lead)
    np.testing.assert_allclose(got[0], refine_circles(moved[firsts], second[:, 1:4])[position], rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(got[1], 1 / (1 + np.exp(-second[position, 0])), atol=1e-5)
    for k in firsts:  # a group's first is judged as without groups
        np.testing.assert_allclose([g[k] for g in got[1:]], [p[k] for p in plain[1:]], atol=1e-5)
    untouched = dataclasses.replace(cnn, group=1e-9).judge(work, fruit_map, xyr)
    for a, b in zip(untouched, plain):
        np.testing.assert_allclose(a, b, atol=1e-6)
    assert read_judge(tmp_path, group=0.1).group == 0.1
    with pytest.raises(InputError, match="0 radii or more"):
        CnnJudge(cnn.model, 0.5, cnn.sha256, group=-0.1)


def test_a_judge_without_the_aspect_gives_squares(tmp_path) -> None:
    """Judges written before the aspect have four outputs: their boxes stay square."""
    torch.manual_seed(0)
    net = CnnJudgeNet().eval()
    net.dense[-1] = torch.nn.Linear(64, 4)
    cnn = _cnn(tmp_path, net)
    rng = np.random.default_rng(2)
    work, fruit_map = rng.integers(0, 256, (60, 80, 3)).astype(np.uint8), rng.uniform(0, 1, (60, 80)).astype(np.float32)
    moved, p, aspect = cnn.judge(work, fruit_map, np.array([[30.0, 30.0, 10.0], [50.0, 20.0, 8.0]]))
    assert moved.shape == (2, 3) and p.shape == (2,) and aspect.tolist() == [1.0, 1.0]


def test_a_judge_without_the_extent_judges_four_channels(tmp_path) -> None:
    """Judges written before the image's extent take R, G, B and the map: their ONNX input says so,
    and the judge crops accordingly."""
    torch.manual_seed(0)
    net = CnnJudgeNet(channels=4).eval()
    cnn = _cnn(tmp_path, net)
    assert cnn.channels == 4
    rng = np.random.default_rng(5)
    work, fruit_map = rng.integers(0, 256, (60, 80, 3)).astype(np.uint8), rng.uniform(0, 1, (60, 80)).astype(np.float32)
    xyr = np.array([[30.0, 30.0, 10.0], [5.0, 50.0, 12.0]])
    moved, p, _ = cnn.judge(work, fruit_map, xyr)
    with torch.no_grad():
        first = net(torch.from_numpy(candidate_crops(work, fruit_map, xyr, channels=4))).numpy()
        want_moved = refine_circles(xyr, first[:, 1:4])
        second = net(torch.from_numpy(candidate_crops(work, fruit_map, want_moved, channels=4))).numpy()
    np.testing.assert_allclose(moved, refine_circles(want_moved, second[:, 1:4]), rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(p, 1 / (1 + np.exp(-second[:, 0])), atol=1e-5)
    assert _cnn(tmp_path, CnnJudgeNet().eval()).channels == CHANNELS


def test_an_ensemble_judges_by_the_mean_of_its_networks(tmp_path) -> None:
    """Several networks exported as one graph: its ONNX output is the plain mean of each member's
    torch output (logits, corrections and aspects alike), and the judge reads it like any other."""
    torch.manual_seed(0)
    members = [CnnJudgeNet().eval() for _ in range(3)]
    cnn = _cnn(tmp_path, CnnJudgeEnsemble(members))
    assert cnn.channels == CHANNELS
    crops = np.random.default_rng(2).uniform(0, 1, (7, CHANNELS, CROP, CROP)).astype(np.float32)
    with torch.no_grad():
        each = [m(torch.from_numpy(crops)).numpy().astype(np.float64) for m in members]
    want = sum(each) / len(each)
    np.testing.assert_allclose(cnn.run(crops), want, atol=1e-5)
    assert np.abs(each[0] - want).max() > 1e-3  # the members differ, so the mean is not any one of them
    with pytest.raises(InputError, match="same crops"):
        CnnJudgeEnsemble([CnnJudgeNet(), CnnJudgeNet(channels=4)])
    with pytest.raises(InputError, match="at least one"):
        CnnJudgeEnsemble([])


def test_exported_bytes_name_no_file_of_the_checkout() -> None:
    """The exporter notes each node's Python stack, with this checkout's paths; export drops it, so
    the same network gives the same bytes (and digest) from any install."""
    import litchi_torch

    torch.manual_seed(0)
    net = CnnJudgeNet().eval()
    data = export_cnn_judge_net(net)
    assert str(Path(litchi_torch.__file__).parent).encode() not in data and b"stack_trace" not in data
    assert export_cnn_judge_net(net) == data
    crops = np.random.default_rng(0).uniform(0, 1, (3, CHANNELS, CROP, CROP)).astype(np.float32)
    with torch.no_grad():
        want = net(torch.from_numpy(crops)).numpy()
    np.testing.assert_allclose(make_session(data).run([OUTPUT], {INPUT: crops})[0], want, atol=1e-5)


def test_cnn_judge_record_is_checked(tmp_path) -> None:
    cnn = _cnn(tmp_path, CnnJudgeNet().eval())
    record = cnn.to_dict()
    with pytest.raises(BundleError, match="threshold"):
        CnnJudge.from_dict(record | {"threshold": 1.0}, tmp_path)
    with pytest.raises(BundleError, match="not a CNN judge"):
        CnnJudge.from_dict({"kind": "cnn"}, tmp_path)
    got = CnnJudge.from_dict(record | {"region_threshold": 0.3, "radius_min_px": 6.0}, tmp_path)
    assert (got.region_threshold, got.radius_min_px) == (0.3, 6.0)
    assert CnnJudge.from_dict(record | {"grid_stride_px": 20.0}, tmp_path).grid_stride_px == 20.0
    older = {
        k: v for k, v in record.items() if k not in ("region_threshold", "radius_min_px", "grid_stride_px")
    }  # written before judges recorded them
    got = CnnJudge.from_dict(older, tmp_path)
    assert (got.region_threshold, got.radius_min_px, got.grid_stride_px) == (0.5, 9.0, 0.0)
    for key, bad in (
        ("region_threshold", 1.0),
        ("region_threshold", -0.1),
        ("region_threshold", "high"),
        ("radius_min_px", 0.5),
        ("radius_min_px", None),
        ("grid_stride_px", -1.0),
        ("grid_stride_px", "dense"),
    ):
        with pytest.raises(BundleError, match=f"{key} must be a number"):
            CnnJudge.from_dict(record | {key: bad}, tmp_path)
    other_size = CnnJudge.from_dict(record | {"crop": 24}, tmp_path)  # the file is intact, the record not
    with pytest.raises(BundleError, match="takes crops of shape"):
        other_size.judge(np.zeros((40, 40, 3), np.uint8), np.zeros((40, 40), np.float32), [[20.0, 20.0, 8.0]])
    (tmp_path / JUDGE_MODEL_FILE).write_bytes(b"not a network")
    with pytest.raises(BundleError, match="not the network") as err:
        read_judge(tmp_path)
    assert "\n" not in str(err.value)
    (tmp_path / JUDGE_MODEL_FILE).unlink()
    with pytest.raises(BundleError, match="not in"):
        read_judge(tmp_path)
    assert (tmp_path / JUDGE_FILE).is_file()


def _disk_crops(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Crops of a red ellipse on green, off-centre by up to a third of its mean radius, scaled by up
    to 25% and as much as 1.5 times wider than high, or higher than wide, in half of them (fruit,
    with their correction and aspect), and green noise in the other half."""
    yy, xx = (np.mgrid[0:CROP, 0:CROP] + 0.5 - CROP / 2) / (CROP / 3)  # in radii of a centred fruit
    crops = np.zeros((n, CHANNELS, CROP, CROP), np.float32)
    crops[:, 4] = 1  # all inside the image
    labels = np.arange(n) % 2 == 0
    targets = np.zeros((n, 4))
    for k in range(n):
        crops[k, 1] = 0.5 + 0.1 * rng.standard_normal((CROP, CROP))
        if labels[k]:
            dx, dy, ds, da = (
                rng.uniform(-0.33, 0.33),
                rng.uniform(-0.33, 0.33),
                rng.uniform(-0.22, 0.22),
                rng.uniform(-0.4, 0.4),
            )
            a = math.exp(da)  # width / height, mean half-side exp(ds)
            half_w, half_h = math.exp(ds) * 2 * a / (1 + a), math.exp(ds) * 2 / (1 + a)
            disk = ((xx - dx) / half_w) ** 2 + ((yy - dy) / half_h) ** 2 <= 1
            crops[k, 0][disk], crops[k, 1][disk], crops[k, 3][disk] = 0.8, 0.2, 1.0
            targets[k] = dx, dy, ds, da
    return crops, labels.astype(float), targets


def test_fit_learns_a_known_answer_and_is_repeatable() -> None:
    rng = np.random.default_rng(0)
    crops, labels, targets = _disk_crops(rng, 480)
    train, test = slice(0, 400), slice(400, 480)
    fit = dict(epochs=12, seed=3, batch=64)
    net = fit_cnn_judge_net(crops[train], labels[train], targets[train], labels[train] > 0, **fit)
    with torch.no_grad():
        out = net(torch.from_numpy(crops[test])).numpy()
    y = labels[test] > 0
    assert (out[y, 0] > 0).mean() > 0.95 and (out[~y, 0] < 0).mean() > 0.95
    error = np.abs(out[y, 1:] - targets[test][y]).mean(0)
    assert (error < 0.5 * np.abs(targets[test][y]).mean(0)).all()  # it corrects and shapes, not just classifies
    again = fit_cnn_judge_net(crops[train], labels[train], targets[train], labels[train] > 0, **fit)
    for a, b in zip(net.state_dict().values(), again.state_dict().values()):
        assert torch.equal(a, b)
    # Varied colours and sharpness change the fit, still learn these disks, and repeat too.
    varied = [
        fit_cnn_judge_net(crops[train], labels[train], targets[train], labels[train] > 0, augment=True, **fit)
        for _ in range(2)
    ]
    assert all(torch.equal(a, b) for a, b in zip(*(v.state_dict().values() for v in varied)))
    assert not torch.equal(varied[0].dense[-1].weight, net.dense[-1].weight)
    with torch.no_grad():
        out = varied[0](torch.from_numpy(crops[test])).numpy()
    assert (out[y, 0] > 0).mean() > 0.95 and (out[~y, 0] < 0).mean() > 0.95
    with pytest.raises(InputError, match="fruit and crops that are not"):
        fit_cnn_judge_net(crops[:10], np.ones(10), targets[:10], np.ones(10, bool), epochs=1)
    with pytest.raises(InputError, match=r"in \[0, 1\]"):
        fit_cnn_judge_net(crops[:10], labels[:10] * 2, targets[:10], np.ones(10, bool), epochs=1)
    with pytest.raises(InputError, match="crops"):
        fit_cnn_judge_net(crops[:10, :3], labels[:10], targets[:10], np.ones(10, bool), epochs=1)
    with pytest.raises(InputError, match=r"\(N, 4\) targets"):
        fit_cnn_judge_net(crops[:10], labels[:10], targets[:10, :3], np.ones(10, bool), epochs=1)


def test_photometric_augmentation_varies_colour_and_sharpness_only() -> None:
    n, generator = 4000, torch.Generator().manual_seed(0)
    grey = torch.full((n, 4, CROP, CROP), 0.5)
    grey[:, 3] = torch.rand(n, CROP, CROP)
    out = _photometric(grey, generator)
    assert torch.equal(out[:, 3], grey[:, 3])  # the classifiers' map is not an image: kept
    # On a flat crop, contrast and blur do nothing: the log gain is brightness plus white balance.
    log_gain = (out[:, :3].mean((2, 3)) / 0.5).log()
    assert log_gain.std().item() == pytest.approx(math.hypot(COLOUR_JITTER, COLOUR_JITTER / 3), rel=0.1)
    assert abs(log_gain.mean().item()) < 0.02
    # An impulse: half the crops are blurred, by up to BLUR_SIGMA. The neighbour's rise over the
    # background, against the peak's, is the kernel's k[1] / k[0]: under 1e-3 below sigma 0.27 px.
    impulse = torch.zeros(n, 4, CROP, CROP)
    impulse[:, :3, CROP // 2, CROP // 2] = 0.5
    rgb = _photometric(impulse, generator)[:, :3, CROP // 2].double()
    background = rgb[:, :, 0]
    ratio = ((rgb[:, :, CROP // 2 + 1] - background) / (rgb[:, :, CROP // 2] - background)).min(1).values.numpy()
    kernel = cv2.getGaussianKernel(7, BLUR_SIGMA)[3:, 0]
    assert (ratio > 1e-3).mean() == pytest.approx(0.5 * (1 - 0.269 / BLUR_SIGMA), abs=0.03)
    assert ratio.max() <= kernel[1] / kernel[0] + 1e-6
    assert 0 <= rgb.min() and rgb.max() <= 1


def test_fitted_judge_logits_in_batches_match_one_batch() -> None:
    """The fit's AUC judges its crops a batch at a time (all at once ran out of memory):
    the same logits as the whole index at once, in the index's order."""
    from litchi_torch.training.judge.fit import _logits

    torch.manual_seed(0)
    net = CnnJudgeNet().eval()
    crops = np.random.default_rng(0).random((11, CHANNELS, CROP, CROP), dtype=np.float32)
    index = np.array([9, 0, 3, 4, 10, 7, 1])
    with torch.no_grad():
        whole = net(torch.from_numpy(crops[index]))[:, 0].numpy()
    np.testing.assert_allclose(_logits(net, crops, index, batch=3), whole, rtol=1e-5, atol=1e-6)
    assert _logits(net, crops, index[:0]).shape == (0,)
