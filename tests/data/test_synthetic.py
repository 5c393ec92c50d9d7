"""Synthetic stereo scenes and boards: the truth is checked against independent references."""

from __future__ import annotations

import itertools

import cv2
import numpy as np
import pytest

from litchi_torch.cli import main
from litchi_torch.config import load_config
from litchi_torch.data.synthetic import (
    CONDITIONS,
    board_object_points,
    cluster_fruit,
    colour_stats,
    format_stats_table,
    make_rig,
    read_dataset,
    read_scene,
    render_boards,
    render_scene,
    voc_colour_stats,
    write_dataset,
)
from litchi_torch.data.synthetic.render import render_view
from litchi_torch.errors import DataError, InputError
from litchi_torch.io import read_image, read_json, read_yaml, write_json

SMALL = (320, 240)


@pytest.fixture(scope="module")
def cfg():
    return load_config()


@pytest.fixture(scope="module")
def cfg_distorted():
    return load_config(
        overrides={"synthetic": {"camera_rotation_deg": 1.5, "distortion_k1": -0.08, "distortion_p1": 0.002}}
    )


@pytest.fixture(scope="module")
def scenes(cfg):
    """One small scene per condition."""
    return {c: render_scene(seed=11, condition=c, size=SMALL, cfg=cfg, index=i) for i, c in enumerate(CONDITIONS)}


# ----------------------------------------------------------------------------------------------------
# the rig and the projections


def test_rig_constants(cfg):
    rig = make_rig(cfg, (1280, 960))
    assert rig.focal_px == pytest.approx(1600.0)  # 6 mm / 3.75 um
    assert rig.baseline_mm == pytest.approx(200.0)
    np.testing.assert_allclose(rig.K["left"][:2, 2], [639.5, 479.5])
    assert make_rig(cfg, (640, 480)).focal_px == pytest.approx(800.0)
    assert rig.ideal


@pytest.mark.parametrize("distorted", [False, True])
def test_projection_matches_cv2(cfg, cfg_distorted, distorted):
    c = cfg_distorted if distorted else cfg
    s = render_scene(seed=3, condition="CN", size=SMALL, cfg=c)
    rig = s.rig
    rvec, _ = cv2.Rodrigues(rig.R)
    centres = np.array([f["centre_mm"] for f in s.truth["fruit"]])
    for view, (rv, tv) in {"left": (np.zeros(3), np.zeros(3)), "right": (rvec, rig.T)}.items():
        ref, _ = cv2.projectPoints(centres, rv, tv, rig.K[view], rig.D[view])
        got = np.array([f[f"circle_{view}"][:2] for f in s.truth["fruit"]])
        np.testing.assert_allclose(got, ref.reshape(-1, 2), atol=2e-3)  # truth is rounded to 1e-3 px
    assert rig.ideal != distorted


@pytest.mark.parametrize("view", ["left", "right"])
def test_rays_reproject_to_their_pixels(cfg_distorted, view):
    """The renderer's ray through a pixel projects back onto that pixel (distortion, rotation included)."""
    rig = make_rig(cfg_distorted, SMALL)
    o, d = rig.rays(view)
    ys, xs = np.mgrid[0 : SMALL[1] : 17, 0 : SMALL[0] : 23]
    pts = o + 900.0 * d[ys.ravel(), xs.ravel()]
    np.testing.assert_allclose(rig.project(pts, view), np.stack([xs.ravel(), ys.ravel()], -1), atol=1e-5)


def test_fruit_silhouette_centred_on_projection(scenes):
    """A fully visible fruit's rendered silhouette is centred on its projected centre (within 1 px)."""
    checked = 0
    for s in scenes.values():
        for f in s.truth["fruit"]:
            if f["visible_fraction_left"] < 0.999:
                continue
            ys, xs = np.nonzero(s.instances == f["id"])
            x, y, r = f["circle_left"]
            assert abs(xs.mean() - x) < 1.0 and abs(ys.mean() - y) < 1.0
            # r is f * mean semi-axis / distance: the silhouette of an ellipsoid (axes up to 1.14:1) seen
            # off-axis, in pixels of a 320x240 image, has an equal-area radius within 20 % of it
            assert np.sqrt(len(xs) / np.pi) == pytest.approx(r, rel=0.2)
            checked += 1
    assert checked >= 5


# ----------------------------------------------------------------------------------------------------
# disparity, visibility, clusters


def test_disparity_is_fB_over_Z(scenes):
    for s in scenes.values():
        fb = s.rig.focal_px * s.rig.baseline_mm
        for f in s.truth["fruit"]:
            assert f["disparity_px"] == pytest.approx(fb / f["centre_mm"][2], abs=1e-3)
            ys, xs = np.nonzero(s.instances == f["id"])
            if not len(ys):
                continue
            # every visible fruit pixel: disparity of a point on the fruit's surface
            z = fb / s.disparity[ys, xs]
            r = max(f["diameter_mm"], 1) * 0.6
            assert np.all(np.abs(z - f["centre_mm"][2]) <= r)
        for c in s.truth["clusters"]:
            assert c["disparity_px"] == pytest.approx(fb / c["centre_mm"][2], abs=1e-3)
        sky = s.disparity == 0
        assert np.all(s.disparity[~sky] > 0)


def test_disparity_matches_projection_on_distorted_rig(cfg_distorted):
    s = render_scene(seed=4, condition="SFN", size=SMALL, cfg=cfg_distorted)
    for f in s.truth["fruit"]:
        ref = (
            s.rig.project(np.array([f["centre_mm"]]), "left")[0, 0]
            - s.rig.project(np.array([f["centre_mm"]]), "right")[0, 0]
        )
        assert f["disparity_px"] == pytest.approx(ref, abs=1e-3)


def test_right_view_sees_the_same_fruit_at_the_disparity(scenes):
    """The surface point seen at a left fruit pixel projects to (x - disparity, y) in the right view, and
    the right view shows that fruit there unless something nearer hides the point (ideal rig)."""
    for code in ("SFN", "CP"):
        s = scenes[code]
        rig = s.rig
        left, right = render_view(s.scene, rig, "left"), render_view(s.scene, rig, "right")
        o, d = rig.rays("left")
        ys, xs = np.nonzero(s.instances)
        p = o + left.depth[ys, xs, None] * d[ys, xs]
        np.testing.assert_allclose(rig.project(p, "right"), np.stack([xs - s.disparity[ys, xs], ys], -1), atol=1e-4)
        # labels: away from the silhouettes, where rounding to a pixel cannot step off a (foreshortened) rim
        inner = np.zeros_like(s.instances, bool)
        for i in np.unique(s.instances[s.instances > 0]):
            inner |= cv2.erode((s.instances == i).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
        sel = inner[ys, xs]
        xr = np.round(xs - s.disparity[ys, xs]).astype(int)
        sel &= (xr >= 0) & (xr < s.instances.shape[1])
        ys, xs, xr, p = ys[sel], xs[sel], xr[sel], p[sel]
        same = s.instances_right[ys, xr] == s.instances[ys, xs]
        hidden = right.depth[ys, xr] < np.linalg.norm(p - rig.centre("right"), axis=1) - 1.0
        assert np.mean(same | hidden) > 0.99, code
        assert same.mean() > 0.5


def _reference_area(rig, view, centre, rot, axes) -> int:
    """Unoccluded silhouette of an ellipsoid by a plain per-row loop (independent of the renderer)."""
    w, h = rig.size
    k = rig.K[view]
    o = rig.centre(view)
    area = 0
    for y in range(h):
        x = np.arange(w, dtype=float)
        dc = np.stack([(x - k[0, 2]) / k[0, 0], np.full(w, (y - k[1, 2]) / k[1, 1]), np.ones(w)], -1)
        dc = dc @ rig.R if view == "right" else dc
        ol = rot.T @ (o - centre) / axes
        dl = (dc @ rot) / axes
        a = (dl * dl).sum(-1)
        b = 2 * dl @ ol
        cc = ol @ ol - 1
        area += int(np.sum(b * b - 4 * a * cc >= 0))
    return area


def test_visible_fractions_agree_with_masks(scenes):
    for s in list(scenes.values())[:3]:
        sc = s.scene
        for i, f in enumerate(s.truth["fruit"]):
            for view, inst in (("left", s.instances), ("right", s.instances_right)):
                visible = int((inst == f["id"]).sum())
                assert f[f"visible_{view}"] == visible
                ref = _reference_area(s.rig, view, sc.fruit_centre[i], sc.fruit_rot[i], sc.fruit_axes[i])
                assert abs(f[f"area_{view}"] - ref) <= max(2, 0.01 * ref)
                assert f[f"visible_fraction_{view}"] == pytest.approx(visible / f[f"area_{view}"], abs=1e-4)


def test_occlusion_conditions(scenes):
    """*N: only other fruit (or a fruit's own peduncle) ever hide a fruit; *P: leaves and twigs do."""
    for code, s in scenes.items():
        sc = s.scene
        vr = render_view(sc, s.rig, "left")
        np.testing.assert_array_equal(np.where((vr.prim >= 0) & (vr.prim < sc.n_fruit), vr.prim + 1, 0), s.instances)
        covered_by_other = 0
        for i in range(sc.n_fruit):
            silhouette = np.zeros_like(s.instances, bool)
            x1, y1, x2, y2 = s.truth["fruit"][i]["box_left"]
            silhouette[y1 : y2 + 1, x1 : x2 + 1] = True
            hidden = silhouette & (s.instances != i + 1) & (vr.depth < np.linalg.norm(sc.fruit_centre[i]))
            k = vr.prim[hidden]
            others = k[k >= sc.n_fruit] - sc.n_fruit - len(sc.leaf_centre)
            thick = others[(others < 0) | (sc.cyl_radius[np.maximum(others, 0)] >= 3.0)]
            covered_by_other += len(thick)
        if code.endswith("N"):
            assert covered_by_other == 0, code
    frac = [f["visible_fraction_left"] for c in ("SFP", "SBP", "CP") for f in scenes[c].truth["fruit"]]
    assert min(frac) < 0.9


def _union_find_clusters(pts: np.ndarray, thr: float) -> list[int]:
    parent = list(range(len(pts)))

    def find(a):
        while parent[a] != a:
            a = parent[a]
        return a

    for i, j in itertools.combinations(range(len(pts)), 2):
        if np.hypot(*(pts[i] - pts[j])) < thr:
            parent[find(i)] = find(j)
    return [find(i) for i in range(len(pts))]


def test_cluster_rule_matches_loop_reference():
    rng = np.random.default_rng(0)
    for _ in range(20):
        pts = rng.uniform(0, 200, (int(rng.integers(1, 15)), 2))
        labels, cats = cluster_fruit(pts, 40.0)
        ref = _union_find_clusters(pts, 40.0)
        for i, j in itertools.combinations(range(len(pts)), 2):
            assert (labels[i] == labels[j]) == (ref[i] == ref[j])
        sizes = np.bincount(labels)
        assert list(cats) == ["ABC"[min(n, 3) - 1] for n in sizes]


def test_truth_categories_follow_the_40px_rule_at_working_size(cfg, scenes):
    work = cfg.image.working_width / SMALL[0]
    for s in scenes.values():
        pts = np.array([f["circle_left"][:2] for f in s.truth["fruit"]]) * work
        ref = _union_find_clusters(pts, cfg.px(cfg.synthetic.cluster_distance_px))
        for a, b in itertools.combinations(s.truth["fruit"], 2):
            assert (a["cluster_id"] == b["cluster_id"]) == (ref[a["id"] - 1] == ref[b["id"] - 1])
        for c in s.truth["clusters"]:
            assert c["category"] == "ABC"[min(len(c["fruit_ids"]), 3) - 1]
            boxes = np.array([s.truth["fruit"][i - 1]["box_left"] for i in c["fruit_ids"]])
            assert c["box_left"] == [*boxes[:, :2].min(0).tolist(), *boxes[:, 2:].max(0).tolist()]


def test_scene_statistics(cfg):
    """Default scenes: 3-12 fruit, mixed A/B/C clusters, fruit mostly 0.4-1.0 m away (reported)."""
    cats, depths, diam = {"A": 0, "B": 0, "C": 0}, [], []
    for i in range(12):
        s = render_scene(seed=5, condition=CONDITIONS[i % 6], size=SMALL, cfg=cfg, index=i)
        n = len(s.truth["fruit"])
        assert cfg.synthetic.min_fruit <= n <= cfg.synthetic.max_fruit
        for c in s.truth["clusters"]:
            cats[c["category"]] += 1
        for f in s.truth["fruit"]:
            depths.append(f["centre_mm"][2])
            diam.append(2 * f["circle_left"][2] * cfg.image.working_width / SMALL[0])
    depths, diam = np.array(depths), np.array(diam)
    print(
        f"\nclusters {cats}; depth mm p10/50/90 {np.percentile(depths, [10, 50, 90]).round()}; "
        f"fruit diameter px at 640x480 p10/50/90 {np.percentile(diam, [10, 50, 90]).round(1)}"
    )
    assert min(cats.values()) >= 2
    lo, hi = cfg.synthetic.depth_range_mm
    assert depths.min() >= lo - 100 and depths.max() <= hi + 100
    assert np.mean((depths > 400) & (depths < 1000)) > 0.6


# ----------------------------------------------------------------------------------------------------
# determinism, files, errors


def test_same_seed_same_images_other_seed_different(cfg):
    a = render_scene(seed=7, condition="SBP", size=SMALL, cfg=cfg)
    b = render_scene(seed=7, condition="SBP", size=SMALL, cfg=cfg)
    c = render_scene(seed=8, condition="SBP", size=SMALL, cfg=cfg)
    np.testing.assert_array_equal(a.left, b.left)
    np.testing.assert_array_equal(a.right, b.right)
    np.testing.assert_array_equal(a.disparity, b.disparity)
    assert a.truth == b.truth
    assert not np.array_equal(a.left, c.left)


def test_write_read_round_trip(tmp_path, cfg):
    summary = write_dataset(tmp_path / "ds", 2, seed=2, size=SMALL, cfg=cfg)
    assert summary["conditions"] == ["SFP", "SFN"]
    folders = read_dataset(tmp_path / "ds")
    assert len(folders) == 2
    ref = render_scene(seed=2, condition="SFN", size=SMALL, cfg=cfg, index=1)
    got = read_scene(folders[1])
    np.testing.assert_array_equal(got.left, ref.left)
    np.testing.assert_array_equal(got.right, ref.right)
    np.testing.assert_array_equal(got.instances, ref.instances)
    np.testing.assert_array_equal(got.instances_right, ref.instances_right)
    np.testing.assert_array_equal(got.disparity, ref.disparity)
    assert got.truth == ref.truth
    np.testing.assert_array_equal(read_image(folders[1] / "mask.png")[..., 0] > 0, ref.mask)
    calib = read_yaml(tmp_path / "ds" / "calibration_true.yaml")
    np.testing.assert_allclose(calib["K1"], ref.rig.K["left"])
    np.testing.assert_allclose(calib["T"], ref.rig.T)
    assert calib["image_size"] == list(SMALL)
    np.testing.assert_allclose(got.rig.R, ref.rig.R)


@pytest.mark.parametrize(
    "damage, message",
    [
        (lambda t: [], "must be a mapping, got list"),
        (lambda t: {**t, "schema_version": 9}, "schema version 9 (expected 1)"),
        (lambda t: {k: v for k, v in t.items() if k != "fruit"}, "'fruit' must be a list, got None"),
        (
            lambda t: {**t, "fruit": [{**t["fruit"][0], "box_left": [1, 2, 3]}]},
            "fruit 0: 'box_left' must be a list of 4 numbers, got [1, 2, 3]",
        ),
        (
            lambda t: {**t, "fruit": [{**t["fruit"][0], "visible_fraction_left": "most"}]},
            "fruit 0: 'visible_fraction_left' must be a float",
        ),
        (
            lambda t: {**t, "clusters": [{**t["clusters"][0], "fruit_ids": [999]}]},
            "cluster 0: 'fruit_ids' [999] name fruit that are not in 'fruit'",
        ),
        (lambda t: {**t, "image_size": [640]}, "'image_size' must be [width, height] in px"),
    ],
)
def test_a_damaged_truth_is_one_data_error(damage, message, tmp_path, cfg, capsys):
    """Each fault of a scene's truth.json is named with its file, not met later as a KeyError."""
    write_dataset(tmp_path / "ds", 1, seed=2, size=SMALL, cfg=cfg)
    path = tmp_path / "ds" / "scenes" / "0000" / "truth.json"
    write_json(path, damage(read_json(path)))
    with pytest.raises(DataError) as info:
        read_scene(path.parent)
    assert str(path) in str(info.value) and message in str(info.value) and "litchi synth" in str(info.value)
    assert main(["train", "--data", f"synthetic:{tmp_path / 'ds'}", "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err


def test_bad_arguments(tmp_path, cfg):
    with pytest.raises(InputError, match="number of scenes"):
        write_dataset(tmp_path / "x", 0, cfg=cfg)
    with pytest.raises(InputError, match="unknown condition"):
        render_scene(condition="SUNNY", cfg=cfg)
    with pytest.raises(InputError, match="unsupported image size"):
        render_scene(size=(500, 500), cfg=cfg)
    with pytest.raises(InputError, match="seed"):
        render_scene(seed=-1, cfg=cfg)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--scenes", "0"], "--scenes"),
        (["--condition", "XYZ"], "unknown condition"),
        (["--size", "500x500"], "unsupported --size"),
    ],
)
def test_cli_errors_exit_2_with_one_line(tmp_path, capsys, argv, message):
    rc = main(["synth", "--out", str(tmp_path / "o"), *argv])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and message in err


def test_cli_writes_dataset(tmp_path, capsys):
    assert main(["synth", "--out", str(tmp_path / "o"), "--scenes", "1", "--seed", "1", "--condition", "CP"]) == 0
    out = capsys.readouterr().out.strip().splitlines()  # what it wrote and where the format is, in two lines
    assert len(out) == 2 and out[0].startswith("wrote 1 scenes") and "docs/data.md" in out[1], out
    s = read_scene(tmp_path / "o" / "scenes" / "0000")
    assert s.truth["condition"] == "CP" and s.left.shape == (480, 640, 3)


# ----------------------------------------------------------------------------------------------------
# calibration boards


def test_boards_found_in_every_pose_of_both_cameras(cfg):
    pairs, poses, rig = render_boards(cfg, (640, 480), seed=0)
    assert len(pairs) == cfg.synthetic.board_views == 15
    obj = board_object_points(cfg)
    pattern = tuple(cfg.stereo.calibration.board_pattern)
    for (left, right), (rot, t) in zip(pairs, poses):
        for view, img in (("left", left), ("right", right)):
            ok, corners = cv2.findChessboardCornersSB(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY), pattern)
            assert ok, view
            true = rig.project(obj @ rot.T + t, view)
            c = corners.reshape(-1, 2)
            err = min(np.abs(c - true).max(), np.abs(c[::-1] - true).max())  # the board's symmetric
            assert err < 0.5


# ----------------------------------------------------------------------------------------------------
# appearance


def test_contact_sheet_of_all_conditions(tmp_path, scenes):
    tiles = []
    for code, s in scenes.items():
        tile = np.hstack([s.left, s.right]).copy()
        cv2.putText(tile, code, (6, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (255, 255, 255), 2)
        tiles.append(tile)
        # fruit are redder than everything else in every condition
        stats = colour_stats([s.left], [s.mask])
        assert stats["fruit"]["r_minus_b"]["mean"] > stats["other"]["r_minus_b"]["mean"] + 0.15, code
    sheet = np.vstack([np.hstack(tiles[i : i + 2]) for i in range(0, 6, 2)])
    path = tmp_path / "contact_sheet.png"
    cv2.imwrite(str(path), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
    print(f"\ncontact sheet: {path}")
    # back-lit fruit are darker than front-lit fruit
    mean = {c: scenes[c].left[scenes[c].mask].mean() for c in ("SFN", "SBN")}
    assert mean["SBN"] < mean["SFN"]


def test_colour_stats_against_numpy_reference():
    rng = np.random.default_rng(1)
    img = rng.integers(0, 256, (12, 10, 3), dtype=np.uint8)
    mask = rng.random((12, 10)) < 0.4
    st = colour_stats([img], [mask])
    x = img.astype(np.float64) / 255
    rb = x[..., 0] - x[..., 2]
    y = 0.299 * x[..., 0] + 0.587 * x[..., 1] + 0.114 * x[..., 2]
    cb = (x[..., 2] - y) * 0.564 + 0.5
    lab = cv2.cvtColor(img.astype(np.float32) / 255, cv2.COLOR_RGB2Lab)
    for side, sel in (("fruit", mask), ("other", ~mask)):
        for name, ref in (("r_minus_b", rb), ("cb", cb), ("b_star", lab[..., 2])):
            # kornia's Lab and OpenCV's float Lab agree to ~0.1 b* unit
            tol = 2e-3 if name != "b_star" else 0.15
            assert st[side][name]["mean"] == pytest.approx(ref[sel].mean(), abs=tol)
            assert st[side][name]["std"] == pytest.approx(ref[sel].std(), abs=tol)


@pytest.mark.realdata
def test_colour_stats_synthetic_vs_real(shared_set, scenes):
    """Synthetic fruit / other pixels vs real photographs inside / outside their litchi boxes (printed)."""
    synth = colour_stats([s.left for s in scenes.values()], [s.mask for s in scenes.values()])
    base = shared_set("litchi", "hope_diamond", "Calculate_picking_points", "object_detect_data_voc", "train_140")
    real = voc_colour_stats(base / "train_img", base / "train_hlm", limit=60, max_side=320)
    print("\n" + format_stats_table({"synthetic": synth, "real (hope_diamond)": real}))
    for side in ("fruit", "other"):
        for ch in ("r_minus_b", "cb", "b_star"):
            assert abs(synth[side][ch]["mean"] - real[side][ch]["mean"]) <= 1.0 * real[side][ch]["std"], (side, ch)
