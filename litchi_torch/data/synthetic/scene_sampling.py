"""The random sampling of a canopy :class:`~.scene.Scene` for one of the paper's six conditions (Table 1).

Bunches are built so that the paper's cluster rule (section 2.3: centres closer than 40 px at the
working size are linked; groups of 1, 2, 3+ are categories A, B, C) gives back each bunch: inside a
bunch every fruit has a neighbour well inside the rule's distance, and fruit of different bunches are
well outside it. The truth is still computed by the rule itself (:func:`cluster_fruit`).

The light, each bunch's depth and place, the peduncles and branches and the leaves (with occluders
in front of fruit under the ``*P`` conditions) are all drawn from one random generator.
"""

from __future__ import annotations

import numpy as np

from litchi_torch.config import Config
from litchi_torch.data.synthetic.rig import StereoRig
from litchi_torch.data.synthetic.scene import Light, Scene, check_condition, cluster_fruit
from litchi_torch.errors import ConfigError

__all__ = ["sample_scene"]


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _frame(axis: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A random rotation whose third column is ``axis``."""
    a = _unit(axis)
    t = _unit(np.cross(a, rng.normal(size=3)))
    return np.stack([t, np.cross(a, t), a], 1)


def _light(condition: str, rng: np.random.Generator) -> Light:
    side = rng.choice([-1.0, 1.0])
    if condition.startswith("SF"):  # sun behind the cameras, above: bright, hard shadows
        sun_dir = _unit(np.array([side * rng.uniform(0.1, 0.5), -rng.uniform(0.5, 0.9), -rng.uniform(0.6, 1.0)]))
        return Light(
            sun_dir,
            np.array([3.2, 3.0, 2.6]),
            np.array([0.55, 0.65, 0.85]),
            np.array([0.18, 0.2, 0.12]),
            np.array([0.35, 0.55, 1.0]),
            np.array([0.75, 0.85, 1.0]),
            exposure=rng.uniform(0.8, 1.0),
        )
    if condition.startswith("SB"):  # sun behind the canopy: dark fruit, bright sky, rims and glowing leaves
        sun_dir = _unit(np.array([side * rng.uniform(0.1, 0.4), -rng.uniform(0.4, 0.8), rng.uniform(0.6, 1.0)]))
        return Light(
            sun_dir,
            np.array([3.4, 3.1, 2.6]),
            np.array([0.45, 0.5, 0.6]),
            np.array([0.12, 0.13, 0.08]),
            np.array([1.1, 1.2, 1.35]),
            np.array([1.5, 1.5, 1.45]),
            exposure=rng.uniform(1.2, 1.5),
        )
    return Light(
        None,
        np.zeros(3),
        np.array([1.05, 1.08, 1.1]),
        np.array([0.3, 0.32, 0.25]),
        np.array([0.82, 0.84, 0.88]),
        np.array([0.92, 0.93, 0.95]),
        exposure=rng.uniform(0.9, 1.1),
    )


def _sample_depth(cfg: Config, rng: np.random.Generator) -> float:
    lo, hi = cfg.synthetic.depth_range_mm
    a, b = cfg.synthetic.depth_shape
    return float(lo + (hi - lo) * rng.beta(a, b))


class _Builder:
    """Accumulates primitives while a scene is sampled."""

    def __init__(self) -> None:
        self.fruit: list[tuple] = []
        self.leaves: list[tuple] = []
        self.cyls: list[tuple] = []

    def cylinder(self, p0, p1, radius, albedo, max_len=90.0) -> None:
        """A cylinder from p0 to p1, split into segments of at most ``max_len`` mm (tight culling boxes)."""
        p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
        length = float(np.linalg.norm(p1 - p0))
        if length < 1e-6:
            return
        axis = (p1 - p0) / length
        n = max(1, int(np.ceil(length / max_len)))
        seg = length / n
        for k in range(n):
            # segments overlap by a radius so that no crack shows between them
            self.cyls.append((p0 + axis * seg * k, axis, seg + (radius if k < n - 1 else 0.0), radius, albedo))

    def leaf(self, centre, along, normal, half_len, half_wid, curve, taper, albedo) -> None:
        u = _unit(np.asarray(along, float))
        n = _unit(np.asarray(normal, float) - np.dot(normal, u) * u)
        self.leaves.append(
            (np.asarray(centre, float), u, np.cross(n, u), n, (half_len, half_wid), curve, taper, albedo)
        )


def _leaf_albedo(rng: np.random.Generator) -> np.ndarray:
    """Litchi leaflets: dark glossy green, some lighter or yellowish (young) ones."""
    palette = np.array([[0.035, 0.085, 0.022], [0.06, 0.13, 0.03], [0.09, 0.17, 0.04], [0.16, 0.22, 0.05]])
    k = rng.choice(len(palette), p=[0.4, 0.3, 0.2, 0.1])
    return palette[k] * rng.uniform(0.8, 1.2, 3)


def _fruit_albedo(rng: np.random.Generator) -> np.ndarray:
    """Mature litchi skin: crimson to rose-red."""
    base = np.array([[0.52, 0.045, 0.05], [0.6, 0.09, 0.08], [0.66, 0.16, 0.13]])
    w = rng.dirichlet([2.0, 2.0, 1.0])
    return w @ base * rng.uniform(0.9, 1.1)


def _build_bunch(cfg: Config, rng: np.random.Generator, size: int, z: float, thr_mm_per_z: float):
    """Fruit of one bunch relative to its first fruit: offsets ``(n,3)`` mm and radii ``(n,3)`` semi-axes."""
    d = cfg.synthetic.fruit_diameter_mm
    axes = []
    for _ in range(size):
        a = d / 2 * rng.uniform(0.9, 1.1)
        axes.append([a * rng.uniform(0.95, 1.03), a * rng.uniform(0.95, 1.03), a * rng.uniform(1.02, 1.14)])
    axes = np.array(axes)
    offs = [np.zeros(3)]
    for k in range(1, size):
        for _ in range(40):
            j = rng.integers(k)
            rk, rj = axes[k, :2].mean(), axes[j, :2].mean()
            theta = rng.uniform(-0.15 * np.pi, 1.15 * np.pi)  # mostly below or beside the parent (y down)
            s = rng.uniform(0.62, 0.85) * min(thr_mm_per_z * (z + offs[j][2]), rk + rj)
            dz = np.sqrt(max((rk + rj) ** 2 * 1.05 - s * s, 0.0)) * rng.uniform(1.0, 1.3) * rng.choice([-1.0, 1.0])
            cand = offs[j] + np.array([s * np.cos(theta), s * np.sin(theta), dz])
            others = np.array(offs)
            if np.all(np.linalg.norm(others - cand, axis=1) >= 0.97 * (axes[:k, :2].mean(1) + rk)):
                offs.append(cand)
                break
        else:
            break  # no room for more fruit: a smaller bunch
    return np.array(offs), axes[: len(offs)]


def _inside_both(rig: StereoRig, centres: np.ndarray, radius_mm: np.ndarray, margin: float) -> bool:
    w, h = rig.size
    for view in ("left", "right"):
        uv = rig.project(centres, view)
        zc = rig.to_camera(centres, view)[:, 2]
        r = rig.focal_px * radius_mm / zc + margin
        if np.any(uv[:, 0] < r) or np.any(uv[:, 1] < r) or np.any(uv[:, 0] > w - 1 - r) or np.any(uv[:, 1] > h - 1 - r):
            return False
    return True


def _occludes(rig: StereoRig, centres: np.ndarray, radii: np.ndarray, fc: np.ndarray, fr: np.ndarray) -> np.ndarray:
    """Which fruit (spheres ``fc (F,3)``, ``fr (F,)``) spheres ``(S,3)``, ``(S,)`` may hide in either view:
    ``(S, F)``."""
    centres = np.asarray(centres, float).reshape(-1, 3)
    radii = np.broadcast_to(np.asarray(radii, float), (len(centres),))
    out = np.zeros((len(centres), len(fc)), bool)
    for view in ("left", "right"):
        b = rig.sphere_boxes(centres, radii, view)[:, None]
        fb = rig.sphere_boxes(fc, fr, view)[None]
        overlap = (
            (fb[..., 0] < b[..., 2]) & (b[..., 0] < fb[..., 2]) & (fb[..., 1] < b[..., 3]) & (b[..., 1] < fb[..., 3])
        )
        nearer = (rig.to_camera(centres, view)[:, 2] - radii)[:, None] < (rig.to_camera(fc, view)[:, 2] + fr)[None]
        out |= overlap & nearer
    return out


def sample_scene(cfg: Config, rig: StereoRig, rng: np.random.Generator, condition: str, seed: int = 0) -> Scene:
    """Draw a random scene for ``condition`` (one of :data:`CONDITIONS`) seen by ``rig``.

    Args:
        cfg: the configuration (``synthetic`` section; the cluster rule from ``recognition``).
        rig: the stereo rig (image size included: the cluster rule is applied at the working size).
        rng: the random generator (the scene is a pure function of its state).
        condition: the Table 1 code.
        seed: texture seed stored with the scene.

    Returns:
        The scene, with 3 to ``synthetic.max_fruit`` fruit inside both views.
    """
    check_condition(condition)
    sy = cfg.synthetic
    w, h = rig.size
    work = cfg.image.working_width / w
    thr_px = cfg.px(cfg.synthetic.cluster_distance_px) / work  # rule distance at this image size
    thr_mm_per_z = thr_px / rig.focal_px  # rule distance in mm at unit depth
    light = _light(condition, rng)
    b = _Builder()

    # --- fruit bunches -------------------------------------------------------------------------------
    target = int(rng.integers(sy.min_fruit, sy.max_fruit + 1))
    sizes_p = np.array(sy.bunch_size_weights, float)
    centres: list[np.ndarray] = []
    bunch_of: list[int] = []
    axes_all: list[np.ndarray] = []
    tops: list[tuple[np.ndarray, float]] = []
    attempts = 0
    if sy.min_fruit > sy.max_fruit:
        raise ConfigError(f"synthetic.min_fruit ({sy.min_fruit}) must not exceed synthetic.max_fruit ({sy.max_fruit})")
    # give up on the target only after many tries, and never below min_fruit while tries remain
    while len(centres) < target and (attempts < 60 or (len(centres) < sy.min_fruit and attempts < 400)):
        attempts += 1
        size = int(min(rng.choice(len(sizes_p), p=sizes_p / sizes_p.sum()) + 1, target - len(centres)))
        z = _sample_depth(cfg, rng)
        offs, axes = _build_bunch(cfg, rng, size, z, thr_mm_per_z)
        disp = rig.focal_px * rig.baseline_mm / z
        x_lo = min(disp + 0.1 * w, w * 0.9)
        u, v = rng.uniform(x_lo, w * 0.95), rng.uniform(0.12 * h, 0.85 * h)
        ray = np.array([(u - rig.K["left"][0, 2]) / rig.focal_px, (v - rig.K["left"][1, 2]) / rig.focal_px, 1.0])
        anchor = ray * z
        anchor[1] -= offs[:, 1].mean()
        anchor[0] -= offs[:, 0].mean()
        cand = anchor + offs
        if not _inside_both(rig, cand, axes.max(1), margin=2.0):
            continue
        uv = rig.project(cand, "left") * work
        if centres:
            other = rig.project(np.array(centres), "left") * work
            if np.linalg.norm(uv[:, None] - other[None], axis=-1).min() < 1.35 * cfg.px(
                cfg.synthetic.cluster_distance_px
            ):
                continue
        labels, _ = cluster_fruit(uv, cfg.px(cfg.synthetic.cluster_distance_px))
        if labels.max() != 0:
            continue  # the bunch would not read as one cluster
        bid = len(tops)
        for c, a in zip(cand, axes):
            centres.append(c)
            axes_all.append(a)
            bunch_of.append(bid)
        top = cand[np.argmin(cand[:, 1] - axes[:, 2])]
        tops.append((np.array([cand[:, 0].mean(), (cand[:, 1] - axes[:, 2]).min() - rng.uniform(12, 30), top[2]]), z))

    fc = np.array(centres).reshape(-1, 3)
    fa = np.array(axes_all).reshape(-1, 3)
    bunch = np.array(bunch_of, np.int64)
    frot, falb = [], []
    for i in range(len(fc)):
        node = tops[bunch[i]][0]
        hang = _unit(fc[i] - node)  # the stalk pulls the fruit's axis
        frot.append(_frame(0.5 * hang + 0.5 * np.array([0.0, 1.0, 0.0]) + rng.normal(0, 0.15, 3), rng))
        falb.append(_fruit_albedo(rng))
    frot = np.array(frot).reshape(-1, 3, 3)

    # --- peduncles and branches ---------------------------------------------------------------------
    stalk = np.array([0.16, 0.13, 0.05])
    bark = np.array([0.13, 0.085, 0.05])
    for i in range(len(fc)):
        node = tops[bunch[i]][0]
        top = fc[i] - frot[i][:, 2] * fa[i, 2] * 0.92
        b.cylinder(node, top, rng.uniform(0.8, 1.3), stalk * rng.uniform(0.8, 1.2, 3), max_len=40.0)
    branch_pts = []
    for node, z in tops:
        up = node + np.array([rng.normal(0, 15), -rng.uniform(30, 80), rng.normal(0, 10)])
        b.cylinder(node, up, rng.uniform(1.5, 2.5), stalk * 0.9, max_len=40.0)
        direction = _unit(np.array([rng.choice([-1.0, 1.0]), rng.uniform(-0.5, 0.3), rng.uniform(-0.3, 0.3)]))
        b.cylinder(
            up - direction * rng.uniform(80, 500),
            up + direction * rng.uniform(60, 300),
            rng.uniform(3.0, 5.5),
            bark * rng.uniform(0.8, 1.2, 3),
        )
        branch_pts.append((up, direction))

    fr = fa.max(1) * 1.01

    def allowed(centre: np.ndarray, radius: float) -> bool:
        """Background leaves and branches never hide a fruit; only the occluders placed below do (*P)."""
        return not _occludes(rig, centre, radius, fc, fr).any()

    # Drop the branch segments that could hide a fruit (they end in the foliage); peduncles (thinner
    # than 3 mm) hang above their own fruit and stay.
    if len(fc):
        keep = []
        for cyl in b.cyls:
            if cyl[3] < 3.0:
                keep.append(cyl)
                continue
            pts = cyl[0] + cyl[1] * np.linspace(0, cyl[2], max(2, int(cyl[2] / 8) + 1))[:, None]
            if not _occludes(rig, pts, cyl[3] + 4.0, fc, fr).any():
                keep.append(cyl)
        b.cyls = keep

    # --- leaves: leaflets along the branches, a canopy behind, occluders in front -------------------
    def add_leaf(centre, along, normal, scale=1.0) -> bool:
        hl = rng.uniform(40, 70) * scale
        hw = hl * rng.uniform(0.25, 0.4)
        radius = np.hypot(hl, hw) * 1.1
        if not allowed(np.asarray(centre), radius):
            return False
        curve = (rng.uniform(-0.002, 0.002), rng.uniform(0.004, 0.012) * rng.choice([-1.0, 1.0]))
        b.leaf(centre, along, normal, hl, hw, curve, rng.uniform(0.0, 0.35), _leaf_albedo(rng))
        return True

    # leaflets in pairs along the twigs around each bunch (litchi leaves are pinnate)
    for up, direction in branch_pts:
        for _ in range(int(rng.integers(5, 10))):
            t = rng.uniform(-400, 250)
            base = up + direction * t
            for side in (-1.0, 1.0):
                out = _unit(side * np.cross(direction, [0.0, 0.3, 1.0]) + rng.normal(0, 0.4, 3) + [0, 0.4, 0])
                add_leaf(base + out * rng.uniform(45, 75), out, rng.normal(0, 0.6, 3) + [0, -1.0, -0.7])
    zmax = float(fc[:, 2].max()) if len(fc) else 1000.0
    n_canopy = int(sy.canopy_leaves * rng.uniform(0.8, 1.2))
    for _ in range(n_canopy):
        z = zmax + 60 + rng.exponential(400)
        u, v = rng.uniform(-0.05 * w, 1.05 * w), rng.uniform(-0.05 * h, 1.05 * h)
        c = np.array([(u - rig.K["left"][0, 2]) / rig.focal_px * z, (v - rig.K["left"][1, 2]) / rig.focal_px * z, z])
        along = rng.normal(size=3) + np.array([0.0, 0.6, 0.0])
        add_leaf(c, along, rng.normal(size=3) + np.array([0.0, -0.5, -1.0]), scale=rng.uniform(1.0, 1.5))
    if condition.endswith("P"):
        # cover part of about half of the fruit with a leaf or a twig 20-200 mm in front of it: the
        # occluder's midline passes beside the fruit's line of sight, at a random share of its radius
        for i in np.nonzero(rng.random(len(fc)) < 0.5)[0]:
            zf = fc[i, 2]
            gap = rng.uniform(20, 200)
            scale = (zf - gap) / zf  # slides the occluder along the left line of sight
            # from the outside of the bunch, so that the occluder does not bury the fruit's neighbours
            outward = fc[i] - fc[bunch == bunch[i]].mean(0)
            outward[2] = 0.0
            outward = outward / max(np.linalg.norm(outward), 1e-9) * 1.5
            lateral = _unit(outward + np.array([rng.normal(), rng.normal(), 0.0]) * 0.6)
            along = _unit(np.cross(lateral, [0.0, 0.0, 1.0]) + rng.normal(0, 0.25, 3))
            r = fa[i, :2].mean()
            if rng.random() < 0.75:
                hl = rng.uniform(40, 65)
                hw = hl * rng.uniform(0.28, 0.4)
                centre = (fc[i] + lateral * (r + hw / scale) * rng.uniform(0.55, 1.0)) * scale
                b.leaf(
                    centre,
                    along,
                    rng.normal(0, 0.4, 3) + np.array([0.0, -0.3, -1.5]),
                    hl,
                    hw,
                    (0.0, rng.uniform(0.004, 0.012)),
                    rng.uniform(0.0, 0.3),
                    _leaf_albedo(rng),
                )
            else:
                centre = (fc[i] + lateral * r * rng.uniform(0.3, 0.9)) * scale
                b.cylinder(centre - along * 250, centre + along * 250, rng.uniform(1.5, 3.0), bark, max_len=60.0)

    def stack(items, k, shape):
        return np.array([it[k] for it in items], float).reshape(shape)

    L, C = b.leaves, b.cyls
    return Scene(
        condition=condition,
        light=light,
        seed=seed,
        fruit_centre=fc,
        fruit_rot=frot,
        fruit_axes=fa,
        fruit_albedo=np.array(falb).reshape(-1, 3),
        fruit_blush=rng.uniform(0.0, 0.5, len(fc)),
        bunch=bunch,
        leaf_centre=stack(L, 0, (-1, 3)),
        leaf_u=stack(L, 1, (-1, 3)),
        leaf_v=stack(L, 2, (-1, 3)),
        leaf_n=stack(L, 3, (-1, 3)),
        leaf_size=stack(L, 4, (-1, 2)),
        leaf_curve=stack(L, 5, (-1, 2)),
        leaf_taper=stack(L, 6, (-1,)),
        leaf_albedo=stack(L, 7, (-1, 3)),
        cyl_p0=stack(C, 0, (-1, 3)),
        cyl_axis=stack(C, 1, (-1, 3)),
        cyl_len=stack(C, 2, (-1,)),
        cyl_radius=stack(C, 3, (-1,)),
        cyl_albedo=stack(C, 4, (-1, 3)),
        backdrop_z=float(rng.uniform(3500, 6000)),
        backdrop_sky=float(rng.uniform(0.04, 0.16) + (0.04 if condition.startswith("SB") else 0.0)),
    )
