"""Rendering whole scenes with their truth, and the on-disk format of a synthetic dataset (one owner).

Folder format (``SCHEMA_VERSION`` 1)::

    DIR/
      calibration_true.yaml      the true rig: image_size [w, h], K1 D1 K2 D2 (OpenCV k1 k2 p1 p2 k3),
                                 R T (left -> right: X_r = R X_l + T, mm), baseline_mm, focal_px
      scenes/0000/
        left.png, right.png      uint8 RGB stereo pair (raw: distorted / unrectified if so configured)
        mask.png                 uint8, left view: 255 = fruit, 0 = other
        instances.png            uint16, left view: fruit id (1..F), 0 = no fruit
        instances_right.png      uint16, the same for the right view
        disparity.npy            float32 (H, W), left view: x_left - x_right (px) of the surface point
                                 seen at each pixel; 0 on the sky / backdrop (infinitely far)
        truth.json               see below
      boards/                    with --boards: left_00.png ... left_14.png, right_00.png ... right_14.png,
                                 boards.yaml (pattern, square_mm, the board pose of every view)

``truth.json``: ``schema_version``, ``condition`` (SFP SFN SBP SBN CP CN), ``seed``, ``index``,
``image_size`` [w, h], ``camera`` (K_left, K_right, baseline_mm, focal_px, ideal), ``rule`` (the
cluster rule: ``working_size``, ``threshold_px`` at the working size), and

- ``fruit``: ``id`` (as in instances.png), ``cluster_id``, ``bunch_id`` (the bunch it was hung in),
  ``centre_mm`` [X, Y, Z] left camera frame, ``diameter_mm``, ``circle_left`` / ``circle_right`` [x, y, r]
  (projected centre; r = f * mean semi-axis / distance), ``box_left`` / ``box_right`` [x1, y1, x2, y2]
  of the whole (unoccluded) fruit, ``area_left`` / ``area_right`` its unoccluded pixels,
  ``visible_left`` / ``visible_right`` its visible pixels, ``visible_fraction_left`` / ``_right``,
  ``disparity_px`` of its centre;
- ``clusters``: ``id``, ``category`` A/B/C by the paper's 40 px rule (section 2.3) on the left centres
  at the working size, ``fruit_ids``, ``box_left`` / ``box_right`` (union of the fruit boxes),
  ``centre_mm`` (mean of the fruit centres), ``disparity_px`` (of that centre).

All pixel coordinates are at the stored image size, origin at the top-left pixel centre.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from litchi_torch.config import Config, load_config
from litchi_torch.data.synthetic.render import Backdrop, finish, render_view, shadow_map
from litchi_torch.data.synthetic.rig import StereoRig, make_rig
from litchi_torch.data.synthetic.scene import CONDITIONS, Scene, check_condition, cluster_fruit
from litchi_torch.data.synthetic.scene_sampling import sample_scene
from litchi_torch.errors import DataError, InputError
from litchi_torch.io import read_image, read_json, read_yaml, write_image, write_json, write_yaml
from litchi_torch.outputs import OutputKind, atomic_write, replacing_folder
from litchi_torch.progress import each

__all__ = [
    "SCHEMA_VERSION",
    "FORMAT",
    "SyntheticScene",
    "render_scene",
    "scene_truth",
    "write_scene",
    "write_dataset",
    "is_dataset",
    "DATASET_KIND",
    "read_scene",
    "check_truth",
    "read_dataset",
]

SCHEMA_VERSION = 1
FORMAT = __doc__[__doc__.index("Folder format") :]


@dataclass
class SyntheticScene:
    """One rendered stereo pair with its exact truth.

    Attributes:
        left, right: ``uint8 (H, W, 3)`` RGB.
        instances, instances_right: ``uint16 (H, W)`` fruit id per pixel (0 = none).
        disparity: ``float32 (H, W)`` left-view disparity (px; 0 = sky).
        truth: the ``truth.json`` dictionary (see :data:`FORMAT`).
        rig: the true stereo rig.
        scene: the 3-D scene (``None`` when read from disk).
    """

    left: np.ndarray
    right: np.ndarray
    instances: np.ndarray
    instances_right: np.ndarray
    disparity: np.ndarray
    truth: dict[str, Any]
    rig: StereoRig
    scene: Scene | None = field(default=None, repr=False)

    @property
    def mask(self) -> np.ndarray:
        """``bool (H, W)`` left-view fruit mask."""
        return self.instances > 0


def _scene_rng(seed: int, index: int) -> np.random.Generator:
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"seed must be a non-negative integer, got {seed!r}")
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(index)]))


def scene_truth(cfg: Config, rig: StereoRig, scene: Scene, views: dict) -> dict[str, Any]:
    """The ``truth.json`` dictionary of a rendered scene (``views``: ``{"left": ViewRender, "right": ...}``)."""
    w, h = rig.size
    work = cfg.image.working_width / w
    thr = cfg.px(cfg.synthetic.cluster_distance_px)
    c = scene.fruit_centre
    uv = {v: rig.project(c, v) for v in views}
    dist = {v: np.linalg.norm(c - rig.centre(v), axis=1) for v in views}
    r_mm = scene.fruit_axes.mean(1)
    labels, cats = cluster_fruit(uv["left"] * work, thr)
    disp = uv["left"][:, 0] - uv["right"][:, 0]
    fruit = []
    for i in range(scene.n_fruit):
        rec: dict[str, Any] = {
            "id": i + 1,
            "cluster_id": int(labels[i]),
            "bunch_id": int(scene.bunch[i]),
            "centre_mm": c[i].round(3).tolist(),
            "diameter_mm": round(float(2 * r_mm[i]), 3),
        }
        for v, vr in views.items():
            visible = int((vr.prim == i).sum())
            area = int(vr.fruit_area[i])
            rec[f"circle_{v}"] = [
                round(float(uv[v][i, 0]), 3),
                round(float(uv[v][i, 1]), 3),
                round(float(rig.focal_px * r_mm[i] / dist[v][i]), 3),
            ]
            rec[f"box_{v}"] = vr.fruit_box[i].tolist()
            rec[f"area_{v}"] = area
            rec[f"visible_{v}"] = visible
            rec[f"visible_fraction_{v}"] = round(visible / area, 4) if area else 0.0
        rec["disparity_px"] = round(float(disp[i]), 4)
        fruit.append(rec)
    clusters = []
    for k, cat in enumerate(cats):
        members = np.nonzero(labels == k)[0]
        centre = c[members].mean(0)
        rec = {
            "id": k,
            "category": str(cat),
            "fruit_ids": (members + 1).tolist(),
            "centre_mm": centre.round(3).tolist(),
        }
        for v, vr in views.items():
            b = vr.fruit_box[members]
            b = b[b[:, 0] >= 0]
            rec[f"box_{v}"] = (
                [int(b[:, 0].min()), int(b[:, 1].min()), int(b[:, 2].max()), int(b[:, 3].max())] if len(b) else None
            )
        rec["disparity_px"] = round(float(rig.disparity(centre[None])[0]), 4)
        clusters.append(rec)
    return {
        "schema_version": SCHEMA_VERSION,
        "condition": scene.condition,
        "image_size": [w, h],
        "camera": {
            "K_left": rig.K["left"].tolist(),
            "K_right": rig.K["right"].tolist(),
            "baseline_mm": rig.baseline_mm,
            "focal_px": rig.focal_px,
            "ideal": rig.ideal,
        },
        "rule": {"working_size": [cfg.image.working_width, cfg.image.working_height], "threshold_px": thr},
        "fruit": fruit,
        "clusters": clusters,
    }


def _disparity_map(rig: StereoRig, points: np.ndarray) -> np.ndarray:
    """Left-view disparity of the surface point seen at each pixel (0 where nothing but sky)."""
    h, w = points.shape[:2]
    out = np.zeros(h * w, np.float32)
    p = points.reshape(-1, 3)
    hit = np.isfinite(p[:, 0])
    if rig.ideal:  # exact and fast: d = f B / Z
        out[hit] = rig.focal_px * rig.baseline_mm / p[hit, 2]
    else:
        out[hit] = rig.disparity(p[hit])
    return out.reshape(h, w)


def render_scene(
    seed: int = 0,
    condition: str | None = None,
    size: tuple[int, int] = (640, 480),
    cfg: Config | None = None,
    index: int = 0,
) -> SyntheticScene:
    """Render one synthetic stereo scene with its truth; a pure function of its arguments.

    Args:
        seed: dataset seed (non-negative integer).
        condition: a code of :data:`CONDITIONS`; ``None`` draws one from the scene's generator.
        size: ``(width, height)`` with the sensor's aspect (640x480 and 1280x960 are the documented ones).
        cfg: configuration (default: ``configs/paper.yaml``).
        index: scene index in the dataset; the generator is seeded by ``(seed, index)``.

    Raises:
        InputError: unknown condition, unsupported size or a negative seed.

    Example:
        >>> s = render_scene(seed=1, condition="CN", size=(320, 240))
        >>> s.left.shape, s.truth["condition"]
        ((240, 320, 3), 'CN')
    """
    cfg = cfg or load_config()
    rng = _scene_rng(seed, index)
    if condition is None:
        condition = CONDITIONS[int(rng.integers(len(CONDITIONS)))]
    check_condition(condition)
    rig = make_rig(cfg, size)
    scene = sample_scene(cfg, rig, rng, condition, seed=int(rng.integers(2**31)))
    mm_per_px = 1000.0 / rig.focal_px  # texel ~ one image pixel at 1 m
    shadows = shadow_map(scene, texel=max(mm_per_px, 1.0))
    backdrop = Backdrop(scene, rig)
    views = {v: render_view(scene, rig, v, shadows, backdrop) for v in ("left", "right")}
    sy = cfg.synthetic
    blur = sy.blur_sigma_px * rig.size[0] / 640.0
    images = {v: finish(views[v].image, blur, sy.noise_std, rng) for v in views}
    inst = {
        v: np.where((vr.prim >= 0) & (vr.prim < scene.n_fruit), vr.prim + 1, 0).astype(np.uint16)
        for v, vr in views.items()
    }
    truth = scene_truth(cfg, rig, scene, views)
    truth["seed"], truth["index"] = int(seed), int(index)
    return SyntheticScene(
        images["left"],
        images["right"],
        inst["left"],
        inst["right"],
        _disparity_map(rig, views["left"].points),
        truth,
        rig,
        scene,
    )


def write_scene(folder: str | Path, s: SyntheticScene) -> Path:
    """Write one scene in the documented layout (see :data:`FORMAT`); returns the folder."""
    folder = Path(folder)
    write_image(folder / "left.png", s.left)
    write_image(folder / "right.png", s.right)
    write_image(folder / "mask.png", (s.mask * 255).astype(np.uint8))
    write_image(folder / "instances.png", s.instances)
    write_image(folder / "instances_right.png", s.instances_right)
    with atomic_write(folder / "disparity.npy", "wb") as fh:
        np.save(fh, s.disparity.astype(np.float32))
    write_json(folder / "truth.json", s.truth)
    return folder


def _read_u16(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None or img.ndim != 2:
        raise DataError(f"cannot read a one-channel image: {path}")
    return img.astype(np.uint16)


#: What the readers of ``truth.json`` rely on: per fruit and per cluster, each key's length (a list
#: of numbers) or type. A cluster box is ``None`` where no member is in that view.
_FRUIT_KEYS: dict[str, int | type] = {
    "id": int,
    "centre_mm": 3,
    "circle_left": 3,
    "circle_right": 3,
    "box_left": 4,
    "box_right": 4,
    "visible_fraction_left": float,
    "visible_fraction_right": float,
}
_CLUSTER_KEYS: dict[str, int | type] = {
    "category": str,
    "fruit_ids": list,
    "centre_mm": 3,
    "box_left": 4,
    "box_right": 4,
}


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _check_entry(entry: Any, keys: dict[str, int | type], where: str) -> None:
    """Raise a DataError naming ``where`` and the first key of ``entry`` not as ``keys`` say."""
    if not isinstance(entry, dict):
        raise DataError(f"{where} must be a mapping, got {type(entry).__name__}")
    for key, want in keys.items():
        value = entry.get(key)
        if key.startswith("box") and where.startswith("cluster") and value is None:
            continue
        ok = (
            (isinstance(want, int) and isinstance(value, list) and len(value) == want and all(map(_is_number, value)))
            or (want is float and _is_number(value))
            or (want is int and isinstance(value, int) and not isinstance(value, bool))
            or (want in (str, list) and isinstance(value, want))
        )
        if not ok:
            shape = f"a list of {want} numbers" if isinstance(want, int) else f"a {want.__name__}"
            raise DataError(f"{where}: '{key}' must be {shape}, got {value!r}")


def check_truth(truth: Any, source: str | Path) -> dict[str, Any]:
    """``truth`` (a scene's ``truth.json``, read from ``source``) once it has the schema version and
    the keys, lengths and types its readers rely on (:data:`FORMAT`).

    Raises:
        DataError: one line naming the file and the first fault, with what to do.
    """
    fix = "render the set again with `litchi synth`"
    try:
        if not isinstance(truth, dict):
            raise DataError(f"must be a mapping, got {type(truth).__name__}")
        if truth.get("schema_version") != SCHEMA_VERSION:
            raise DataError(f"schema version {truth.get('schema_version')} (expected {SCHEMA_VERSION})")
        size = truth.get("image_size")
        if not (isinstance(size, list) and len(size) == 2 and all(isinstance(v, int) and v > 0 for v in size)):
            raise DataError(f"'image_size' must be [width, height] in px, got {size!r}")
        for key, keys in (("fruit", _FRUIT_KEYS), ("clusters", _CLUSTER_KEYS)):
            if not isinstance(truth.get(key), list):
                raise DataError(f"'{key}' must be a list, got {truth.get(key)!r}")
            for k, entry in enumerate(truth[key]):
                _check_entry(entry, keys, f"{key[:-1] if key == 'clusters' else key} {k}")
        ids = {f["id"] for f in truth["fruit"]}
        for k, cl in enumerate(truth["clusters"]):
            if not set(cl["fruit_ids"]) <= ids:
                raise DataError(f"cluster {k}: 'fruit_ids' {cl['fruit_ids']} name fruit that are not in 'fruit'")
    except DataError as exc:
        raise DataError(f"{source}: {exc}; {fix}") from None
    return truth


def read_scene(path: str | Path) -> SyntheticScene:
    """Read one scene folder (``DIR/scenes/NNNN``) written by :func:`write_scene`.

    The rig comes from ``../../calibration_true.yaml`` when present, else from the truth's camera.

    Raises:
        DataError: a file is missing or malformed, or the schema version is not supported.
    """
    path = Path(path)
    if not (path / "truth.json").is_file():
        raise DataError(f"not a synthetic scene folder (no truth.json): {path}")
    truth = check_truth(read_json(path / "truth.json"), path / "truth.json")
    calib = path.parent.parent / "calibration_true.yaml"
    if calib.is_file():
        rig = StereoRig.from_dict(read_yaml(calib))
    else:
        cam = truth["camera"]
        k = np.array(cam["K_left"], float)
        rig = StereoRig(
            tuple(truth["image_size"]),
            {"left": k, "right": np.array(cam["K_right"], float)},
            {"left": np.zeros(5), "right": np.zeros(5)},
            np.eye(3),
            np.array([-cam["baseline_mm"], 0.0, 0.0]),
        )
    try:
        disparity = np.load(path / "disparity.npy")
    except (OSError, ValueError) as exc:
        raise DataError(f"cannot read {path / 'disparity.npy'}: {exc}") from None
    return SyntheticScene(
        read_image(path / "left.png"),
        read_image(path / "right.png"),
        _read_u16(path / "instances.png"),
        _read_u16(path / "instances_right.png"),
        disparity,
        truth,
        rig,
    )


def read_dataset(root: str | Path) -> list[Path]:
    """The scene folders of a dataset written by :func:`write_dataset`, in order.

    Raises:
        DataError: ``root`` has no ``scenes/*/truth.json``.
    """
    folders = sorted(p.parent for p in Path(root).glob("scenes/*/truth.json"))
    if not folders:
        raise DataError(f"no synthetic scenes under {root} (expected scenes/NNNN/truth.json)")
    return folders


def write_dataset(
    out_dir: str | Path,
    n_scenes: int,
    seed: int = 0,
    condition: str | None = None,
    size: tuple[int, int] = (640, 480),
    boards: bool = False,
    cfg: Config | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """Render and write a synthetic dataset in the documented folder format (:data:`FORMAT`).

    Args:
        out_dir: output folder (created).
        n_scenes: number of scenes (>= 1).
        seed: dataset seed; scene ``i`` uses the generator seeded by ``(seed, i)``.
        condition: one code for every scene, or ``None`` to cycle SFP, SFN, SBP, SBN, CP, CN.
        size: image size ``(width, height)``.
        boards: also render the calibration boards (``boards/``).
        cfg: configuration (default: ``configs/paper.yaml``).
        progress: draw a progress bar (scenes done, time left) on stderr.

    Returns:
        A summary: ``out_dir``, ``scenes`` (folders), ``conditions``, ``fruit``, ``clusters`` per category,
        ``boards`` (folder or ``None``), ``format`` (:data:`FORMAT`).

    Raises:
        InputError: ``n_scenes < 1``, an unknown condition, an unsupported size or a bad seed.
    """
    cfg = cfg or load_config()
    if isinstance(n_scenes, bool) or not isinstance(n_scenes, (int, np.integer)) or n_scenes < 1:
        raise InputError(f"the number of scenes must be a positive integer, got {n_scenes!r}")
    if condition is not None:
        check_condition(condition)
    _scene_rng(seed, 0)
    rig = make_rig(cfg, size)
    out = Path(out_dir)
    conds, n_fruit, cats = [], 0, {"A": 0, "B": 0, "C": 0}
    # Built beside and moved into place whole: an earlier set's scenes never mix with these.
    with replacing_folder(out, DATASET_KIND) as tmp:
        write_yaml(tmp / "calibration_true.yaml", rig.to_dict())
        for i in each(range(n_scenes), desc="synth", unit="scene", enabled=progress):
            cond = condition or CONDITIONS[i % len(CONDITIONS)]
            s = render_scene(seed, cond, size, cfg, index=i)
            write_scene(tmp / "scenes" / f"{i:04d}", s)
            conds.append(cond)
            n_fruit += len(s.truth["fruit"])
            for c in s.truth["clusters"]:
                cats[c["category"]] += 1
        if boards:
            from litchi_torch.data.synthetic.boards import write_boards

            write_boards(tmp / "boards", cfg, size, seed)
    return {
        "out_dir": str(out),
        "scenes": [str(out / "scenes" / f"{i:04d}") for i in range(n_scenes)],
        "conditions": conds,
        "fruit": n_fruit,
        "clusters": cats,
        "boards": str(out / "boards") if boards else None,
        "format": FORMAT,
    }


def is_dataset(folder: Path) -> bool:
    """Whether ``folder`` holds a synthetic dataset (:data:`FORMAT`), which a new one may replace."""
    return (folder / "calibration_true.yaml").is_file() and (folder / "scenes").is_dir()


DATASET_KIND = OutputKind("a synthetic dataset", is_dataset, folder=True)
