"""Ray casting of a :class:`~litchi_torch.data.synthetic.scene.Scene` through one camera of the rig.

Every pixel's ray (from :meth:`StereoRig.rays`, lens distortion included) is intersected analytically
with the primitives: ellipsoids (fruit), cupped leaf patches (a paraboloid cut by a lanceolate
outline) and cylinders (branches, peduncles). The loop runs over primitives, each one vectorised over
the pixels of its conservative screen box; a depth buffer keeps the nearest hit. Both views are cast
from the same 3-D scene, so occlusion, texture and disparity are consistent between them.

Shading (linear RGB, then exposure, a soft shoulder and the sRGB curve): Lambert diffuse from the sun
with hard shadows from a shadow map cast along the sun direction (shared by both views), a sky term
by normal elevation, Blinn-Phong highlights (glossy leaves, waxy fruit), light through back-lit
leaves, and a rim halo on back-lit fruit. Fruit skin: Worley-cell tubercles (bump-mapped normals,
dark crevices, tiny spikes) with yellowish blush patches; leaves: midrib, veins and a paler
underside; bark: fractal noise. The backdrop is a foliage plane with sky showing through it.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from litchi_torch.data.synthetic.rig import StereoRig
from litchi_torch.data.synthetic.scene import Scene
from litchi_torch.data.synthetic.texture import Texture2D, fbm, value_noise, worley

__all__ = ["ViewRender", "render_view", "ShadowMap", "shadow_map", "Backdrop", "tone_map", "finish"]

_EPS = 1e-6


# ----------------------------------------------------------------------------------------------------
# ray-primitive intersections: o (3,) or (N,3), d (N,3) unit -> t (N,) distance, inf on a miss


def _quadratic_roots(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Both real roots of ``a t^2 + b t + c = 0`` (stable for a -> 0); NaN where there are none."""
    disc = b * b - 4 * a * c
    ok = disc >= 0
    sq = np.sqrt(np.where(ok, disc, 0.0))
    q = -0.5 * (b + np.where(b >= 0, sq, -sq))
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = np.where(np.abs(a) > 1e-12, q / a, np.nan)
        t2 = np.where(np.abs(q) > 1e-12, c / q, np.nan)
    t1[~ok] = np.nan
    t2[~ok] = np.nan
    return t1, t2


def hit_ellipsoid(o, d, centre, rot, axes) -> np.ndarray:
    """Ellipsoid ``|rot.T (x - centre) / axes| = 1``: nearest entry distance ``(N,)``."""
    oc = ((o - centre) @ rot) / axes
    dl = (d @ rot) / axes
    a = (dl * dl).sum(-1)
    b = 2 * (oc * dl).sum(-1)
    c = (oc * oc).sum(-1) - 1.0
    disc = b * b - 4 * a * c
    t = (-b - np.sqrt(np.maximum(disc, 0.0))) / (2 * a)
    return np.where((disc >= 0) & (t > _EPS), t, np.inf)


def _leaf_inside(u: np.ndarray, v: np.ndarray, half_len: float, half_wid: float, taper: float) -> np.ndarray:
    """Leaf outline: ``|v| <= w(u)`` with a lanceolate width profile, base at u = -half_len."""
    s = u / half_len
    width = half_wid * np.power(np.clip(1 - s * s, 0, None), 0.65) * (1 - taper * s) / (1 + taper * 0.3)
    return (np.abs(s) <= 1) & (np.abs(v) <= width)


def hit_leaf(o, d, centre, eu, ev, n, size, curve, taper) -> np.ndarray:
    """Cupped leaf: local height ``w = ku u^2 + kv v^2`` over the (u, v) outline; nearest distance ``(N,)``."""
    q = o - centre
    au, bu = d @ eu, q @ eu
    av, bv = d @ ev, q @ ev
    an, bn = d @ n, q @ n
    ku, kv = curve
    a = ku * au * au + kv * av * av
    b = 2 * (ku * au * bu + kv * av * bv) - an
    c = ku * bu * bu + kv * bv * bv - bn
    best = np.full(np.broadcast_shapes(np.shape(au), np.shape(bu)), np.inf)
    for t in _quadratic_roots(a, b, c):
        ok = np.isfinite(t) & (t > _EPS)
        tt = np.where(ok, t, 0.0)
        ok &= _leaf_inside(bu + tt * au, bv + tt * av, size[0], size[1], taper)
        best = np.where(ok & (t < best), t, best)
    return best


def hit_cylinder(o, d, p0, axis, length, radius) -> np.ndarray:
    """Open cylinder from ``p0`` along unit ``axis``: nearest distance ``(N,)`` on its side."""
    q = o - p0
    da, qa = d @ axis, q @ axis
    dp = d - da[:, None] * axis
    qp = q - np.atleast_1d(qa)[..., None] * axis
    a = (dp * dp).sum(-1)
    b = 2 * (dp * qp).sum(-1)
    c = (qp * qp).sum(-1) - radius * radius
    disc = b * b - 4 * a * c
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (-b - np.sqrt(np.maximum(disc, 0.0))) / (2 * a)
    s = qa + t * da
    return np.where((disc >= 0) & (a > 1e-12) & (t > _EPS) & (s >= 0) & (s <= length), t, np.inf)


def _intersect(scene: Scene, k: int, o, d) -> np.ndarray:
    """Distance along rays ``d`` to primitive ``k`` (fruit, then leaves, then cylinders)."""
    f, nl = scene.n_fruit, len(scene.leaf_centre)
    if k < f:
        return hit_ellipsoid(o, d, scene.fruit_centre[k], scene.fruit_rot[k], scene.fruit_axes[k])
    if k < f + nl:
        j = k - f
        return hit_leaf(
            o,
            d,
            scene.leaf_centre[j],
            scene.leaf_u[j],
            scene.leaf_v[j],
            scene.leaf_n[j],
            scene.leaf_size[j],
            scene.leaf_curve[j],
            scene.leaf_taper[j],
        )
    j = k - f - nl
    return hit_cylinder(o, d, scene.cyl_p0[j], scene.cyl_axis[j], scene.cyl_len[j], scene.cyl_radius[j])


def _raycast(scene: Scene, boxes: np.ndarray, rays, shape: tuple[int, int], fruit_stats: bool = False):
    """Z-buffer every primitive over its box. ``rays(y0, y1, x0, x1) -> (o, d (N,3))``.

    Returns ``t (H,W)``, ``prim (H,W)`` int (-1 = nothing) and, with ``fruit_stats``, per fruit the
    unoccluded pixel count ``(F,)`` and box ``(F,4)`` (x1, y1, x2, y2 inclusive; -1 when unseen).
    """
    h, w = shape
    tbuf = np.full((h, w), np.inf)
    pbuf = np.full((h, w), -1, np.int32)
    area = np.zeros(scene.n_fruit, np.int64)
    fbox = np.full((scene.n_fruit, 4), -1, np.int64)
    for k, (x0, y0, x1, y1) in enumerate(boxes):
        if x1 <= x0 or y1 <= y0:
            continue
        o, d = rays(y0, y1, x0, x1)
        t = _intersect(scene, k, o, d).reshape(y1 - y0, x1 - x0)
        hit = np.isfinite(t)
        if not hit.any():
            continue
        if fruit_stats and k < scene.n_fruit:
            ys, xs = np.nonzero(hit)
            area[k] = len(ys)
            fbox[k] = (x0 + xs.min(), y0 + ys.min(), x0 + xs.max(), y0 + ys.max())
        sub_t = tbuf[y0:y1, x0:x1]
        nearer = t < sub_t
        sub_t[nearer] = t[nearer]
        pbuf[y0:y1, x0:x1][nearer] = k
    return tbuf, pbuf, area, fbox


# ----------------------------------------------------------------------------------------------------
# shadows


@dataclass
class ShadowMap:
    """Depth towards the sun of the first surface along each sun ray, on an orthographic grid.

    Attributes:
        sun_dir: ``(3,)`` unit vector towards the sun.
        e1, e2: ``(3,)`` grid axes perpendicular to ``sun_dir``.
        origin: ``(2,)`` grid coordinates (mm) of texel (0, 0); ``texel``: its size (mm).
        height: ``(H, W)`` ``p . sun_dir`` of the first surface seen from the sun (-inf where none).
    """

    sun_dir: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    origin: np.ndarray
    texel: float
    height: np.ndarray

    def lit(self, p: np.ndarray) -> np.ndarray:
        """Share of sunlight reaching points ``(N,3)`` in [0, 1] (2x2 percentage-closer filtering)."""
        g = (np.stack([p @ self.e1, p @ self.e2], -1) - self.origin) / self.texel - 0.5
        i0 = np.floor(g).astype(np.int64)
        frac = g - i0
        hgt = p @ self.sun_dir
        hh, ww = self.height.shape
        out = np.zeros(len(p))
        for dx in (0, 1):
            for dy in (0, 1):
                x, y = i0[:, 0] + dx, i0[:, 1] + dy
                inside = (x >= 0) & (x < ww) & (y >= 0) & (y < hh)
                occ = self.height[np.clip(y, 0, hh - 1), np.clip(x, 0, ww - 1)]
                wgt = (frac[:, 0] if dx else 1 - frac[:, 0]) * (frac[:, 1] if dy else 1 - frac[:, 1])
                out += wgt * (~inside | (hgt >= occ - 2.0))
        return out


def shadow_map(scene: Scene, texel: float, near_mm: float = 500.0) -> ShadowMap | None:
    """Cast the scene from the sun (orthographic) at ``texel`` mm; ``None`` when there is no sun.

    The map covers the primitives within ``near_mm`` behind the farthest fruit (the shadows a viewer
    can notice); farther points are treated as lit.
    """
    sun_dir = scene.light.sun_dir
    if sun_dir is None:
        return None
    e1 = np.cross(sun_dir, [0.0, 1.0, 0.0])
    e1 = e1 / np.linalg.norm(e1) if np.linalg.norm(e1) > 1e-6 else np.array([1.0, 0.0, 0.0])
    e2 = np.cross(sun_dir, e1)
    hulls = scene.hulls()
    g = np.stack([hulls @ e1, hulls @ e2], -1)  # (P, 8, 2)
    glo, ghi = g.min(1), g.max(1)
    zlim = (scene.fruit_centre[:, 2].max() if scene.n_fruit else 1000.0) + near_mm
    near = hulls[..., 2].min(1) < zlim
    lo, hi = glo[near].min(0), ghi[near].max(0)
    size = np.minimum(np.ceil((hi - lo) / texel).astype(int) + 1, 2048)
    texel = float(max(texel, ((hi - lo) / (size - 1)).max()))
    top = float((hulls @ sun_dir).max()) + 10.0
    boxes = np.concatenate([np.floor((glo - lo) / texel), np.ceil((ghi - lo) / texel) + 1], 1)
    boxes = np.clip(boxes, 0, [size[0], size[1], size[0], size[1]]).astype(np.int64)
    d_one = -sun_dir

    def rays(y0, y1, x0, x1):
        xs, ys = np.meshgrid(np.arange(x0, x1), np.arange(y0, y1))
        gx = lo[0] + (xs.ravel() + 0.5) * texel
        gy = lo[1] + (ys.ravel() + 0.5) * texel
        o = gx[:, None] * e1 + gy[:, None] * e2 + top * sun_dir
        return o, np.broadcast_to(d_one, o.shape)

    t, _, _, _ = _raycast(scene, boxes, rays, (int(size[1]), int(size[0])))
    return ShadowMap(sun_dir, e1, e2, lo, texel, np.where(np.isfinite(t), top - t, -np.inf))


# ----------------------------------------------------------------------------------------------------
# shading


def _fruit_surface(scene: Scene, idx: np.ndarray, p: np.ndarray, seed: int):
    """Albedo, shading normal, specular strength and exponent of fruit points ``p (N,3)``."""
    c = scene.fruit_centre[idx]
    rot = scene.fruit_rot[idx]
    axes = scene.fruit_axes[idx]
    local = np.einsum("nij,ni->nj", rot, p - c)  # rot.T @ (p - c)
    q = local / axes
    n_local = q / axes
    normal = np.einsum("nij,nj->ni", rot, n_local)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    # tubercles: ~4 mm cells on the skin, domes bulge along (p - cell centre)
    cells = local / 2.1 + idx[:, None] * 17.3
    f1, f2, off = worley(cells, seed)
    tangent_off = np.einsum("nij,nj->ni", rot, off)
    tangent_off -= (tangent_off * normal).sum(-1, keepdims=True) * normal
    bump = _unit_rows(normal + 0.9 * tangent_off)
    crevice = np.clip((f2 - f1) / 0.25, 0, 1)  # 0 at the border between two tubercles
    spike = np.clip(1 - f1 / 0.12, 0, 1)
    blush = fbm(local / 9.0 + idx[:, None] * 5.1, seed + 11, octaves=3)
    yellow = np.clip((blush - (1 - scene.fruit_blush[idx])) * 3.0, 0, 1)[:, None]
    albedo = scene.fruit_albedo[idx] * (1 - yellow) + yellow * np.array([0.62, 0.3, 0.12])
    albedo = albedo * (0.6 + 0.4 * crevice)[:, None] * (1 - 0.35 * spike)[:, None]
    albedo = albedo * (0.9 + 0.2 * value_noise(local / 1.3, seed + 3))[:, None]
    return albedo, bump, 0.18 * crevice, 40.0


def _unit_rows(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _leaf_surface(scene: Scene, j: np.ndarray, p: np.ndarray, d: np.ndarray, noise: Texture2D):
    """Albedo, normal (facing the viewer), specular, exponent and 'seen from below' flag of leaf points."""
    q = p - scene.leaf_centre[j]
    eu, ev, en = scene.leaf_u[j], scene.leaf_v[j], scene.leaf_n[j]
    u = (q * eu).sum(-1)
    v = (q * ev).sum(-1)
    ku, kv = scene.leaf_curve[j, 0], scene.leaf_curve[j, 1]
    normal = _unit_rows(en - (2 * ku * u)[:, None] * eu - (2 * kv * v)[:, None] * ev)
    under = (normal * d).sum(-1) > 0
    normal[under] *= -1
    hl, hw = scene.leaf_size[j, 0], scene.leaf_size[j, 1]
    s = u / hl
    rib = np.clip(1 - np.abs(v) / (0.05 * hw + 0.6), 0, 1) * (np.abs(s) < 0.97)
    # side veins run from the midrib towards the tip at ~50 degrees
    veins = np.clip(1 - np.abs(np.sin((u - 0.9 * np.abs(v)) / hl * 14 * np.pi)) / 0.12, 0, 1) * (np.abs(v) > 1.2)
    tone = 0.8 + 0.4 * noise(u / 3.0 + j * 37.0, v / 3.0 + j * 11.0)
    albedo = scene.leaf_albedo[j] * tone[:, None]
    albedo = np.where(under[:, None], albedo * np.array([1.5, 1.35, 1.4]) + 0.01, albedo)
    albedo = albedo * (1 + 0.8 * rib[:, None]) * (1 + 0.25 * veins[:, None])
    return albedo, normal, np.where(under, 0.03, 0.15), 40.0, under


def _cyl_surface(scene: Scene, j: np.ndarray, p: np.ndarray, noise: Texture2D):
    q = p - scene.cyl_p0[j]
    a = scene.cyl_axis[j]
    s = (q * a).sum(-1)
    normal = _unit_rows(q - s[:, None] * a)
    around = np.arctan2((normal * np.cross(a, [0.0, 0.0, 1.0])).sum(-1), normal[:, 2])
    bark = noise(s / 1.5 + j * 13.0, around * 4.0)
    albedo = scene.cyl_albedo[j] * (0.65 + 0.7 * bark)[:, None]
    return albedo, normal, 0.03, 10.0


def _sky(scene: Scene, d: np.ndarray) -> np.ndarray:
    """Sky radiance along directions ``(N,3)`` (gradient with elevation, glow around a back-lit sun)."""
    lt = scene.light
    elev = np.clip(-d[:, 1] * 1.5 + 0.5, 0, 1)[:, None]
    sky = lt.sky_horizon * (1 - elev) + lt.sky_zenith * elev
    if lt.sun_dir is not None:
        cos = np.clip(d @ lt.sun_dir, 0, 1)
        sky = sky + (cos**12 * 1.5 + cos**200 * 8)[:, None] * np.array([1.0, 0.95, 0.85])
    return sky


class Backdrop:
    """Distant foliage on the plane ``z = scene.backdrop_z``: a painted texture of leaves with sky gaps.

    The texture spans what both cameras see of the plane at about one image pixel per texel, so the
    two views see the same foliage (with its small disparity ``f B / z``).

    Args:
        scene: the scene (its seed, backdrop depth and sky share).
        rig: the rig (the plane's visible extent and the texel size).
    """

    def __init__(self, scene: Scene, rig: StereoRig) -> None:
        rng = np.random.default_rng(scene.seed + 101)
        z = scene.backdrop_z
        corners = []
        for view in ("left", "right"):
            o, d = rig.rays(view)
            edge = np.concatenate([d[0], d[-1], d[:, 0], d[:, -1]])
            corners.append(o + edge * ((z - o[2]) / edge[:, 2:]))
        pts = np.concatenate(corners)[:, :2]
        self.texel = z / rig.focal_px
        self.origin = pts.min(0) - 4 * self.texel
        wt, ht = (np.ceil((pts.max(0) - self.origin) / self.texel) + 8).astype(int)
        noise = Texture2D(rng, 256, 5)
        # the gaps are large: evaluate their noise on a 4x coarser grid, then upsample it smoothly
        yy, xx = np.mgrid[0 : ht // 4 + 1, 0 : wt // 4 + 1] * 4.0
        scale = 256.0 / 4000.0 * self.texel  # the pattern repeats every 4 m, beyond the view
        coarse = noise(xx * scale, yy * scale).astype(np.float32)
        fine = cv2.resize(coarse, (coarse.shape[1] * 4, coarse.shape[0] * 4), interpolation=cv2.INTER_LINEAR)[:ht, :wt]
        gaps = fine < np.quantile(noise.table, scene.backdrop_sky)
        albedo = np.zeros((ht, wt, 3), np.float32)
        albedo[:] = (0.012, 0.028, 0.01)
        alpha = (~gaps).astype(np.float32)
        n_leaves = int(2.2 * wt * ht * self.texel**2 / (3.0 * 90 * 30))
        palette = np.array([[0.03, 0.075, 0.02], [0.05, 0.11, 0.03], [0.08, 0.15, 0.035], [0.12, 0.18, 0.04]])
        for _ in range(n_leaves):
            cx, cy = rng.uniform(0, wt), rng.uniform(0, ht)
            if gaps[int(cy), int(cx)] and rng.random() < 0.85:
                continue
            length = rng.uniform(40, 80) / self.texel
            colour = palette[rng.integers(len(palette))] * rng.uniform(0.4, 1.8)
            axes = (max(1, int(length)), max(1, int(length * rng.uniform(0.25, 0.4))))
            angle = rng.uniform(0, 360)
            cv2.ellipse(albedo, (int(cx), int(cy)), axes, angle, 0, 360, colour.tolist(), -1, cv2.LINE_AA)
            cv2.ellipse(alpha, (int(cx), int(cy)), axes, angle, 0, 360, 1.0, -1, cv2.LINE_AA)
        self.texture = np.concatenate([albedo, np.clip(alpha, 0, 1)[..., None]], -1)  # (H, W, 4) float32

    def radiance(self, scene: Scene, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Radiance along rays from ``o (3,)`` in directions ``d (N, 3)``."""
        t = (scene.backdrop_z - o[2]) / np.maximum(d[:, 2], 1e-6)
        p = o + t[:, None] * d
        n = len(p)
        g = np.zeros((-(-n // 1024) * 1024, 2), np.float32)  # remap wants a 2-D map under 32767 rows
        g[:n] = (p[:, :2] - self.origin) / self.texel
        g = g.reshape(-1, 1024, 2)
        tex = cv2.remap(self.texture, g[..., 0], g[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        tex = tex.reshape(-1, 4)[:n].astype(np.float64)
        alb, a = tex[:, :3], tex[:, 3:]
        lt = scene.light
        light = lt.sky * 0.8 + (lt.sun * 0.35 if lt.sun_dir is not None and lt.sun_dir[2] < 0 else 0.0)
        return a * alb * light + (1 - a) * _sky(scene, d)


def _shade(scene: Scene, albedo, normal, spec, expo, p, d, lit, leaf_under=None, fruit=False) -> np.ndarray:
    """Linear radiance of surface points under the scene's light."""
    lt = scene.light
    up = np.clip(-normal[:, 1] * 0.5 + 0.5, 0, 1)[:, None]
    ambient = lt.sky * up + lt.ground * (1 - up)
    rad = albedo * ambient
    if lt.sun_dir is not None:
        ndl = normal @ lt.sun_dir
        sun = lt.sun * lit[:, None]
        rad = rad + albedo * np.clip(ndl, 0, None)[:, None] * sun
        half = _unit_rows(lt.sun_dir - d)
        rad = rad + (np.atleast_1d(spec) * np.clip((normal * half).sum(-1), 0, 1) ** expo)[:, None] * sun
        back = np.clip(d @ lt.sun_dir, 0, 1)  # > 0: looking towards the sun
        if leaf_under is not None:  # sunlight through the leaf: yellow-green glow
            through = np.clip(-ndl, 0, None) * back
            rad = rad + (through * 0.8)[:, None] * sun * np.array([0.22, 0.45, 0.06])
        if fruit:  # rim halo where the skin turns away from the camera
            rim = np.clip(1 - np.abs((normal * d).sum(-1)), 0, 1) ** 3 * back**2
            rad = rad + (rim * 0.8)[:, None] * sun * np.array([1.0, 0.55, 0.35])
    else:  # overcast: a little of the sky's light as a broad sheen
        rad = rad + (np.atleast_1d(spec) * 0.3 * np.clip((normal * -d).sum(-1), 0, 1) ** 8)[:, None] * lt.sky
    return rad


def tone_map(rad: np.ndarray, exposure: float) -> np.ndarray:
    """Linear radiance -> display values in [0, 1]: exposure, a soft shoulder, the sRGB curve."""
    x = rad * exposure
    x = x / (1 + 0.25 * x)  # highlights roll off instead of clipping hard
    x = np.clip(x * 1.25, 0, 1)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


@dataclass
class ViewRender:
    """One rendered view.

    Attributes:
        image: ``(H, W, 3)`` float display RGB in [0, 1] (before blur and noise).
        prim: ``(H, W)`` int32 primitive hit per pixel (fruit ``0..F-1`` first; -1 = backdrop/sky).
        depth: ``(H, W)`` ray distance (mm; inf on the backdrop).
        points: ``(H, W, 3)`` hit points in the left frame (mm; NaN on the backdrop).
        fruit_area: ``(F,)`` unoccluded pixel count of each fruit; ``fruit_box (F, 4)`` its box.
    """

    image: np.ndarray
    prim: np.ndarray
    depth: np.ndarray
    points: np.ndarray
    fruit_area: np.ndarray
    fruit_box: np.ndarray


def render_view(
    scene: Scene, rig: StereoRig, view: str, shadows: ShadowMap | None = None, backdrop: Backdrop | None = None
) -> ViewRender:
    """Ray-cast and shade ``scene`` as seen by ``view`` (``"left"`` or ``"right"``) of ``rig``.

    ``shadows`` (from :func:`shadow_map`) and ``backdrop`` are shared by the two views of a pair.
    """
    backdrop = backdrop or Backdrop(scene, rig)
    noise = Texture2D(np.random.default_rng(scene.seed + 7), 128, 4)
    w, h = rig.size
    origin, dirs = rig.rays(view)
    boxes = rig.hull_boxes(scene.hulls(), view)

    def rays(y0, y1, x0, x1):
        return origin, dirs[y0:y1, x0:x1].reshape(-1, 3)

    t, prim, area, fbox = _raycast(scene, boxes, rays, (h, w), fruit_stats=True)
    d = dirs.reshape(-1, 3)
    tf, pf = t.ravel(), prim.ravel()
    rad = np.zeros((h * w, 3))
    points = np.full((h * w, 3), np.nan)
    hit = pf >= 0
    p = origin + tf[hit, None] * d[hit]
    points[hit] = p
    lit = shadows.lit(p) if shadows is not None else np.ones(len(p))
    seed = scene.seed
    f, nl = scene.n_fruit, len(scene.leaf_centre)
    idx = np.nonzero(hit)[0]
    groups = (pf[idx] < f, (pf[idx] >= f) & (pf[idx] < f + nl), pf[idx] >= f + nl)
    for kind, sel in enumerate(groups):
        if not sel.any():
            continue
        ps, ds, ls, k = p[sel], d[idx[sel]], lit[sel], pf[idx[sel]]
        if kind == 0:
            alb, nrm, spec, ex = _fruit_surface(scene, k, ps, seed)
            rad[idx[sel]] = _shade(scene, alb, nrm, spec, ex, ps, ds, ls, fruit=True)
        elif kind == 1:
            alb, nrm, spec, ex, under = _leaf_surface(scene, k - f, ps, ds, noise)
            rad[idx[sel]] = _shade(scene, alb, nrm, spec, ex, ps, ds, ls, leaf_under=under)
        else:
            alb, nrm, spec, ex = _cyl_surface(scene, k - f - nl, ps, noise)
            rad[idx[sel]] = _shade(scene, alb, nrm, spec, ex, ps, ds, ls)
    bg = ~hit
    rad[bg] = backdrop.radiance(scene, origin, d[bg])
    image = tone_map(rad, scene.light.exposure).reshape(h, w, 3)
    return ViewRender(image, prim, t, points.reshape(h, w, 3), area, fbox)


def finish(image: np.ndarray, blur_sigma: float, noise_std: float, rng: np.random.Generator) -> np.ndarray:
    """Optical blur, sensor noise and quantisation: float ``(H,W,3)`` in [0,1] -> uint8 RGB."""
    if blur_sigma > 0:
        image = cv2.GaussianBlur(image.astype(np.float32), (0, 0), blur_sigma)
    image = image + rng.normal(0.0, noise_std, image.shape).astype(np.float32)
    return np.clip(image * 255.0 + 0.5, 0, 255).astype(np.uint8)
