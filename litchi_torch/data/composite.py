"""Copy-paste compositing: new annotated photographs from cut-out fruit, clusters and leaves.

Fruit and whole clusters are cut along their annotated outlines and pasted, recoloured, rescaled
and flipped, onto other on-tree photographs (copy-paste augmentation, Dwibedi et al. 2017, Ghiasi
et al. 2021); leaf pieces cut from fruit-free parts of a photograph are pasted over some of them.
The truth stays exact: each pasted fruit brings its outline, and every outline is cut down to what
is still visible after the later pastes (a fruit mostly hidden is dropped), so a box is always the
visible fruit's, as in the annotations the cuts come from. Colour jitter (hue towards pink and
orange, saturation, value), white balance, blur, sensor noise and JPEG quality stand for the
varieties, ripeness, cameras and light that one orchard's photographs lack.

Everything is numpy / OpenCV; one image is a function of ``(seed, index)`` alone, so a set is
reproducible and its images can be made in any order. :func:`write_composites` writes a YOLO-seg
folder (``images/``, ``labels/``) that every dataset reader of this package reads.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from litchi_torch.data.annotations import Sample, polygons_to_boxes, sample_folders
from litchi_torch.errors import DataError
from litchi_torch.io import read_image, read_json, write_json
from litchi_torch.outputs import OutputKind, replacing_folder
from litchi_torch.progress import each

__all__ = [
    "COMPOSITE_FORMAT",
    "Cut",
    "CompositeParams",
    "LightParams",
    "relight",
    "cut_fruit",
    "cut_pieces",
    "cut_leaves",
    "recolour",
    "paste",
    "composite_image",
    "write_composites",
    "is_composite_dir",
    "COMPOSITE_KIND",
]

#: ``format`` of the ``composite.json`` a composited set carries.
COMPOSITE_FORMAT = "litchi_torch.composite"


@dataclass(frozen=True)
class Cut:
    """A piece cut from a photograph along outlines.

    Attributes:
        rgb: ``(h, w, 3)`` uint8 pixels of the piece's bounding box.
        alpha: ``(h, w)`` float32 in [0, 1]: the piece's cover (soft at its edge).
        polygons: the fruit outlines in it, each ``(K, 2)`` float64 ``(x, y)`` px in the piece's
            frame; empty for a leaf.
    """

    rgb: np.ndarray
    alpha: np.ndarray
    polygons: tuple[np.ndarray, ...]

    @property
    def diameter(self) -> float:
        """The median fruit's diameter (px): the mean side of its box; 0 for a leaf."""
        if not self.polygons:
            return 0.0
        boxes = polygons_to_boxes(self.polygons)
        return float(np.median((boxes[:, 2] - boxes[:, 0] + boxes[:, 3] - boxes[:, 1]) / 2))


@dataclass(frozen=True)
class CompositeParams:
    """How one composited image is drawn (all ranges are uniform unless said otherwise).

    Attributes:
        size: ``(width, height)`` of the output image (px).
        pastes: how many fruit or clusters are pasted, ``(min, max)``.
        cluster_share: the chance that a paste is a whole cluster rather than one fruit.
        diameter_px: pasted fruit diameter (px), ``(min, max)``, drawn log-uniformly.
        hue_shift: hue shift of a paste in degrees, ``(min, max)``; red is 0, orange +20..+30,
            pink -10..-20.
        saturation: saturation gain of a paste, ``(min, max)``.
        value: brightness gain of a paste, ``(min, max)``.
        leaves: how many leaf pieces are pasted over the image, ``(min, max)``.
        min_visible: a fruit whose visible share of its area falls below this is dropped.
        white_balance: per-channel gain of the whole image, ``(min, max)``.
        blur_sigma_px: Gaussian blur of the whole image (px), ``(min, max)``, with chance ``blur_p``.
        noise_sigma: Gaussian sensor noise (grey levels), ``(min, max)``.
        jpeg_quality: the JPEG quality the image is stored at, ``(min, max)``.
    """

    size: tuple[int, int] = (512, 512)
    pastes: tuple[int, int] = (2, 10)
    cluster_share: float = 0.4
    diameter_px: tuple[float, float] = (12.0, 160.0)
    hue_shift: tuple[float, float] = (-20.0, 30.0)
    saturation: tuple[float, float] = (0.55, 1.2)
    value: tuple[float, float] = (0.7, 1.3)
    leaves: tuple[int, int] = (0, 4)
    min_visible: float = 0.35
    white_balance: tuple[float, float] = (0.85, 1.15)
    blur_sigma_px: tuple[float, float] = (0.5, 1.5)
    blur_p: float = 0.3
    noise_sigma: tuple[float, float] = (0.0, 6.0)
    jpeg_quality: tuple[int, int] = (45, 95)


def _outline_mask(polygon: np.ndarray, height: int, width: int) -> np.ndarray:
    """``(height, width)`` uint8 0/1 fill of one outline."""
    mask = np.zeros((height, width), np.uint8)
    cv2.fillPoly(mask, [np.round(polygon).astype(np.int32)], 1)
    return mask


def _crop(image: np.ndarray, cover: np.ndarray, polygons: Sequence[np.ndarray]) -> Cut | None:
    """The piece of ``image`` under ``cover`` (``(H, W)`` 0/1), outlines moved into its frame."""
    ys, xs = np.nonzero(cover)
    if len(xs) == 0:
        return None
    x0, y0, x1, y1 = xs.min(), ys.min(), xs.max() + 1, ys.max() + 1
    alpha = cv2.GaussianBlur(cover[y0:y1, x0:x1].astype(np.float32), (3, 3), 0.7)
    shift = np.array([x0, y0], np.float64)
    return Cut(image[y0:y1, x0:x1].copy(), alpha, tuple(p - shift for p in polygons))


def cut_fruit(image: np.ndarray, polygons: Sequence[np.ndarray], min_diameter: float = 12.0) -> tuple[list, list]:
    """Single fruit and whole clusters cut from one annotated photograph.

    A cluster is a group of outlines that touch (within 2 px). Fruit cut by the image border and
    fruit smaller than ``min_diameter`` are left out (their outline is not the whole fruit's).

    Args:
        image: ``(H, W, 3)`` uint8 RGB.
        polygons: the fruit outlines, each ``(K, 2)`` ``(x, y)`` px.
        min_diameter: the smallest fruit cut (mean box side, px).

    Returns:
        ``(fruit, clusters)``: lists of :class:`Cut`, a cluster holding two fruit or more.
    """
    h, w = image.shape[:2]
    keep = []
    for p in polygons:
        x0, y0, x1, y1 = polygons_to_boxes([p])[0]
        if x0 > 1 and y0 > 1 and x1 < w - 2 and y1 < h - 2 and (x1 - x0 + y1 - y0) / 2 >= min_diameter:
            keep.append(p)
    masks = [_outline_mask(p, h, w) for p in keep]
    fruit = [c for p, m in zip(keep, masks, strict=True) if (c := _crop(image, m, [p])) is not None]
    if not masks:
        return fruit, []
    union = np.clip(sum(masks), 0, 1).astype(np.uint8)
    _, groups = cv2.connectedComponents(cv2.dilate(union, np.ones((5, 5), np.uint8)))
    clusters = []
    for label in np.unique(groups[union > 0]):
        members = [i for i, m in enumerate(masks) if np.bincount(groups[m > 0], minlength=label + 1).argmax() == label]
        if len(members) >= 2:
            cover = np.clip(sum(masks[i] for i in members), 0, 1).astype(np.uint8)
            cut = _crop(image, cover, [keep[i] for i in members])
            if cut is not None:
                clusters.append(cut)
    return fruit, clusters


def cut_leaves(
    image: np.ndarray, polygons: Sequence[np.ndarray], rng: np.random.Generator, count: int = 4
) -> list[Cut]:
    """Elliptical leaf pieces from the parts of ``image`` away from every fruit.

    A piece is kept when at least 60% of it is greener than red (G > R), so sky and fruit-free
    bowls of a stock photo give none.

    Args:
        image: ``(H, W, 3)`` uint8 RGB.
        polygons: the fruit outlines (kept clear by a margin).
        rng: the random source.
        count: how many tries.
    """
    h, w = image.shape[:2]
    fruit = np.zeros((h, w), np.uint8)
    for p in polygons:
        fruit |= _outline_mask(p, h, w)
    fruit = cv2.dilate(fruit, np.ones((9, 9), np.uint8))
    green = image[..., 1].astype(np.int16) > image[..., 0].astype(np.int16)
    pieces = []
    for _ in range(count):
        a, b = rng.uniform(0.03, 0.12) * w, rng.uniform(0.015, 0.05) * w
        cx, cy, angle = rng.uniform(a, w - a), rng.uniform(a, h - a), rng.uniform(0, 180)
        cover = np.zeros((h, w), np.uint8)
        cv2.ellipse(cover, (round(cx), round(cy)), (round(a), round(max(b, 2))), angle, 0, 360, 1, -1)
        inside = cover > 0
        if inside.sum() == 0 or (fruit[inside] > 0).any() or green[inside].mean() < 0.6:
            continue
        cut = _crop(image, cover, [])
        if cut is not None:
            pieces.append(cut)
    return pieces


def recolour(rgb: np.ndarray, hue_shift: float, saturation: float, value: float) -> np.ndarray:
    """``rgb`` (``(h, w, 3)`` uint8) with its hue turned by ``hue_shift`` degrees and its saturation
    and brightness multiplied by ``saturation`` and ``value`` (OpenCV's 8-bit HSV: hue in 2-degree
    steps, wrapping)."""
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV).astype(np.float32)
    hsv[..., 0] = np.mod(np.round(hsv[..., 0] + hue_shift / 2.0), 180.0)
    hsv[..., 1] = np.clip(hsv[..., 1] * saturation, 0, 255)
    hsv[..., 2] = np.clip(hsv[..., 2] * value, 0, 255)
    return cv2.cvtColor(np.round(hsv).astype(np.uint8), cv2.COLOR_HSV2RGB)


def paste(canvas: np.ndarray, visible: list[np.ndarray], cut: Cut, x: int, y: int) -> list[np.ndarray]:
    """Paste ``cut`` onto ``canvas`` (``(H, W, 3)`` uint8, in place) with its top-left corner at
    ``(x, y)`` px; the part outside the canvas is clipped.

    Args:
        canvas: the image being built.
        visible: each fruit's visible pixels so far, ``(H, W)`` bool, updated in place (hidden where
            the cut covers more than half).
        cut: the piece.
        x, y: where its top-left pixel goes (px).

    Returns:
        The visible masks of the cut's own fruit, ``(H, W)`` bool each, to append to ``visible``.
    """
    H, W = canvas.shape[:2]
    h, w = cut.alpha.shape
    cx0, cy0, cx1, cy1 = max(x, 0), max(y, 0), min(x + w, W), min(y + h, H)
    if cx0 >= cx1 or cy0 >= cy1:
        return []
    sub = (slice(cy0 - y, cy1 - y), slice(cx0 - x, cx1 - x))
    a = cut.alpha[sub][..., None]
    region = canvas[cy0:cy1, cx0:cx1].astype(np.float32)
    canvas[cy0:cy1, cx0:cx1] = np.round(a * cut.rgb[sub] + (1 - a) * region).astype(np.uint8)
    cover = np.zeros((H, W), bool)
    cover[cy0:cy1, cx0:cx1] = cut.alpha[sub] > 0.5
    for m in visible:
        m &= ~cover
    return [_outline_mask(p + (x, y), H, W) > 0 for p in cut.polygons]


def _visible_outline(mask: np.ndarray) -> np.ndarray | None:
    """The outline ``(K, 2)`` float64 px of the largest visible piece of a fruit, or ``None``."""
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return None
    best = max(contours, key=cv2.contourArea)
    return best[:, 0, :].astype(np.float64) if len(best) >= 3 else None


def _scaled(cut: Cut, factor: float, flip: bool) -> Cut:
    """``cut`` resized by ``factor`` (area resampling when shrinking) and mirrored left-right."""
    h, w = cut.alpha.shape
    size = (max(1, round(w * factor)), max(1, round(h * factor)))
    interp = cv2.INTER_AREA if factor < 1 else cv2.INTER_LINEAR
    rgb, alpha = cv2.resize(cut.rgb, size, interpolation=interp), cv2.resize(cut.alpha, size, interpolation=interp)
    sx, sy = size[0] / w, size[1] / h
    polygons = tuple(p * (sx, sy) for p in cut.polygons)
    if flip:
        rgb, alpha = rgb[:, ::-1].copy(), alpha[:, ::-1].copy()
        polygons = tuple(np.column_stack([size[0] - p[:, 0], p[:, 1]]) for p in polygons)
    return Cut(rgb, alpha, polygons)


def _background(image: np.ndarray, polygons: Sequence[np.ndarray], size: tuple[int, int], rng: np.random.Generator):
    """A random crop of ``image`` (1 to 2x zoom, random flip) resized to ``size``, with its outlines."""
    h, w = image.shape[:2]
    zoom = rng.uniform(1.0, 2.0)
    cw, ch = w / zoom, h / zoom
    x0, y0 = rng.uniform(0, w - cw), rng.uniform(0, h - ch)
    sx, sy = size[0] / cw, size[1] / ch
    affine = np.array([[sx, 0, -x0 * sx], [0, sy, -y0 * sy]])
    canvas = cv2.warpAffine(image, affine, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    moved = [(p - (x0, y0)) * (sx, sy) for p in polygons]
    if rng.random() < 0.5:
        canvas = canvas[:, ::-1].copy()
        moved = [np.column_stack([size[0] - p[:, 0], p[:, 1]]) for p in moved]
    return canvas, moved


def _blur_and_noise(
    image: np.ndarray,
    blur_p: float,
    blur_sigma_px: tuple[float, float],
    noise_sigma: tuple[float, float],
    rng: np.random.Generator,
) -> np.ndarray:
    """float32 ``image`` blurred (Gaussian, sigma drawn from ``blur_sigma_px``) with chance
    ``blur_p``, then with Gaussian sensor noise of a sigma drawn from ``noise_sigma`` (grey levels)."""
    if rng.random() < blur_p:
        image = cv2.GaussianBlur(image, (0, 0), rng.uniform(*blur_sigma_px))
    return image + rng.normal(0, rng.uniform(*noise_sigma), image.shape).astype(np.float32)


def _finish(canvas: np.ndarray, params: CompositeParams, rng: np.random.Generator) -> tuple[np.ndarray, int]:
    """White balance, blur and noise of the whole image; returns it and the JPEG quality to store."""
    out = canvas.astype(np.float32) * rng.uniform(*params.white_balance, size=3).astype(np.float32)
    out = _blur_and_noise(out, params.blur_p, params.blur_sigma_px, params.noise_sigma, rng)
    return np.clip(np.round(out), 0, 255).astype(np.uint8), int(
        rng.integers(params.jpeg_quality[0], params.jpeg_quality[1] + 1)
    )


@dataclass(frozen=True)
class LightParams:
    """How a whole training image is re-lit and re-shot (all ranges uniform): another exposure,
    tone curve, camera colour, focus and compression than the orchard's photographs had.

    Attributes:
        gain: brightness gain, ``(min, max)``.
        gamma: tone-curve exponent on [0, 1] intensities, ``(min, max)``.
        hue_shift: hue shift of the whole image in degrees (leaves and fruit alike), ``(min, max)``.
        saturation: saturation gain, ``(min, max)``.
        white_balance: per-channel gain, ``(min, max)``.
        blur_sigma_px: Gaussian blur (px), ``(min, max)``, with chance ``blur_p``.
        noise_sigma: Gaussian sensor noise (grey levels), ``(min, max)``.
        jpeg_quality: JPEG quality it is compressed at and decoded from, ``(min, max)``.
    """

    gain: tuple[float, float] = (0.6, 1.4)
    gamma: tuple[float, float] = (0.7, 1.4)
    hue_shift: tuple[float, float] = (-8.0, 8.0)
    saturation: tuple[float, float] = (0.7, 1.3)
    white_balance: tuple[float, float] = (0.8, 1.2)
    blur_sigma_px: tuple[float, float] = (0.5, 1.5)
    blur_p: float = 0.3
    noise_sigma: tuple[float, float] = (0.0, 6.0)
    jpeg_quality: tuple[int, int] = (40, 95)


def relight(image: np.ndarray, rng: np.random.Generator, params: LightParams = LightParams()) -> np.ndarray:
    """``image`` (``(H, W, 3)`` uint8 RGB) under other light and another camera (:class:`LightParams`);
    the geometry is untouched, so its truth still holds."""
    out = recolour(image, rng.uniform(*params.hue_shift), rng.uniform(*params.saturation), 1.0).astype(np.float32)
    out = 255.0 * (out / 255.0) ** np.float32(rng.uniform(*params.gamma))
    out *= np.float32(rng.uniform(*params.gain)) * rng.uniform(*params.white_balance, size=3).astype(np.float32)
    out = _blur_and_noise(out, params.blur_p, params.blur_sigma_px, params.noise_sigma, rng)
    quality = int(rng.integers(params.jpeg_quality[0], params.jpeg_quality[1] + 1))
    bgr = cv2.cvtColor(np.clip(np.round(out), 0, 255).astype(np.uint8), cv2.COLOR_RGB2BGR)
    ok, jpeg = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise RuntimeError("OpenCV could not encode a JPEG")  # a fault of the OpenCV build, not of the input
    return cv2.cvtColor(cv2.imdecode(jpeg, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def composite_image(
    background: tuple[np.ndarray, Sequence[np.ndarray]],
    fruit: Sequence[Cut],
    clusters: Sequence[Cut],
    leaves: Sequence[Cut],
    params: CompositeParams,
    rng: np.random.Generator,
) -> tuple[np.ndarray, list[np.ndarray], int]:
    """One composited photograph.

    Args:
        background: ``(image, outlines)``: an on-tree photograph (``(H, W, 3)`` uint8 RGB) and its
            fruit outlines (px).
        fruit, clusters, leaves: the pieces to draw from (:func:`cut_fruit`, :func:`cut_leaves`).
        params: the ranges.
        rng: the random source.

    Returns:
        ``(image, outlines, jpeg_quality)``: the ``(height, width, 3)`` uint8 RGB image of
        ``params.size``, the visible outline of every fruit in it (px), and the quality to store it at.
    """
    canvas, outlines = _background(*background, params.size, rng)
    H, W = canvas.shape[:2]
    masks = [_outline_mask(p, H, W) > 0 for p in outlines]
    areas = [float(m.sum()) for m in masks]
    visible = [m.copy() for m in masks]
    for _ in range(int(rng.integers(params.pastes[0], params.pastes[1] + 1))):
        pool = clusters if clusters and rng.random() < params.cluster_share else fruit
        if not pool:
            break
        cut = pool[int(rng.integers(len(pool)))]
        target = float(np.exp(rng.uniform(*np.log(params.diameter_px))))
        cut = _scaled(cut, target / max(cut.diameter, 1.0), bool(rng.random() < 0.5))
        cut = dataclasses.replace(
            cut,
            rgb=recolour(
                cut.rgb, rng.uniform(*params.hue_shift), rng.uniform(*params.saturation), rng.uniform(*params.value)
            ),
        )
        h, w = cut.alpha.shape
        x, y = int(rng.integers(-w // 3, max(W - 2 * w // 3, 1))), int(rng.integers(-h // 3, max(H - 2 * h // 3, 1)))
        own = paste(canvas, visible, cut, x, y)
        masks += own
        areas += [float(m.sum()) for m in own]
        visible += [m.copy() for m in own]
    for _ in range(int(rng.integers(params.leaves[0], params.leaves[1] + 1))):
        if not leaves:
            break
        leaf = _scaled(leaves[int(rng.integers(len(leaves)))], rng.uniform(0.5, 1.5), bool(rng.random() < 0.5))
        h, w = leaf.alpha.shape
        paste(canvas, visible, leaf, int(rng.integers(-w // 2, W - w // 2)), int(rng.integers(-h // 2, H - h // 2)))
    kept = []
    for m, area in zip(visible, areas, strict=True):
        if area > 0 and m.sum() >= params.min_visible * area and (outline := _visible_outline(m)) is not None:
            kept.append(outline)
    image, quality = _finish(canvas, params, rng)
    return image, kept, quality


def is_composite_dir(path: Path) -> bool:
    """Whether ``path`` is a folder :func:`write_composites` wrote."""
    meta = path / "composite.json"
    if not meta.is_file():
        return False
    try:
        return read_json(meta).get("format") == COMPOSITE_FORMAT
    except Exception:  # noqa: BLE001 - an unreadable file is not ours
        return False


COMPOSITE_KIND = OutputKind("a composited set", is_composite_dir, folder=True)


def cut_pieces(samples: Sequence[Sample], seed: int) -> tuple[list, list, list, list]:
    """``(backgrounds, fruit, clusters, leaves)`` of every sample with outlines: each background an
    ``(image, outlines)`` pair, the rest :class:`Cut` lists (:func:`cut_fruit`, :func:`cut_leaves`)."""
    rng = np.random.default_rng([seed, 2**31])
    backgrounds, fruit, clusters, leaves = [], [], [], []
    for s in samples:
        if not s.fruit_polygons:
            continue
        image = read_image(s.image_path)
        polygons = list(s.fruit_polygons)
        backgrounds.append((image, polygons))
        f, c = cut_fruit(image, polygons)
        fruit += f
        clusters += c
        leaves += cut_leaves(image, polygons, rng)
    return backgrounds, fruit, clusters, leaves


def _yolo_line(outline: np.ndarray, width: int, height: int) -> str:
    xy = np.clip(outline / (width, height), 0.0, 1.0)
    return "0 " + " ".join(f"{v:.6f}" for v in xy.ravel())


def _draw(image: np.ndarray, outlines: Sequence[np.ndarray]) -> np.ndarray:
    """The image with each outline and its box drawn (green, yellow)."""
    out = image.copy()
    for p in outlines:
        cv2.polylines(out, [np.round(p).astype(np.int32)], True, (0, 255, 0), 1)
        x0, y0, x1, y1 = np.round(polygons_to_boxes([p])[0]).astype(int)
        cv2.rectangle(out, (x0, y0), (x1, y1), (255, 255, 0), 1)
    return out


def write_composites(
    samples: Sequence[Sample],
    out_dir: str | Path,
    count: int,
    seed: int = 0,
    params: CompositeParams | None = None,
    preview: int = 0,
    progress: bool = False,
) -> dict:
    """Write ``count`` composited photographs as a YOLO-seg folder (with a progress bar if ``progress``).

    ``out_dir`` gets ``images/NNNNN.jpg``, ``labels/NNNNN.txt`` (one normalised outline per line,
    class 0), ``composite.json`` (seed, parameters, sources) and, for the first ``preview`` images,
    ``preview/NNNNN.png`` with the truth drawn. Image ``i`` depends only on ``(seed, i)`` and the
    samples; the folder appears whole or not at all.

    Args:
        samples: annotated photographs with fruit outlines (backgrounds and pieces).
        out_dir: the folder (created; an earlier composited set there is replaced).
        count: how many images.
        seed: the set's seed.
        params: the ranges (default :class:`CompositeParams`).
        preview: how many images also get a drawn copy.

    Returns:
        A summary: ``out_dir``, ``images``, ``fruit``, ``pieces``.

    Raises:
        DataError: no sample has fruit outlines.
    """
    params = params or CompositeParams()
    backgrounds, fruit, clusters, leaves = cut_pieces(samples, seed)
    if not fruit:
        raise DataError("compositing needs photographs with fruit outlines (e.g. yisama_lychee:train)")
    total = 0
    with replacing_folder(out_dir, COMPOSITE_KIND, sample_folders(samples)) as tmp:
        for sub in ("images", "labels", *(("preview",) if preview else ())):
            (tmp / sub).mkdir()
        for i in each(range(count), desc="composite", unit="img", enabled=progress):
            rng = np.random.default_rng([seed, i])
            image, outlines, quality = composite_image(
                backgrounds[int(rng.integers(len(backgrounds)))], fruit, clusters, leaves, params, rng
            )
            ok, data = cv2.imencode(".jpg", image[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, quality])
            (tmp / "images" / f"{i:05d}.jpg").write_bytes(data.tobytes())
            w, h = params.size
            (tmp / "labels" / f"{i:05d}.txt").write_text("".join(_yolo_line(p, w, h) + "\n" for p in outlines))
            if i < preview:
                decoded = cv2.imdecode(data, cv2.IMREAD_COLOR)[..., ::-1]
                cv2.imwrite(str(tmp / "preview" / f"{i:05d}.png"), _draw(decoded, outlines)[..., ::-1])
            total += len(outlines)
        pieces = {
            "backgrounds": len(backgrounds),
            "fruit": len(fruit),
            "clusters": len(clusters),
            "leaves": len(leaves),
        }
        meta = {"format": COMPOSITE_FORMAT, "version": 1, "seed": seed, "count": count}
        write_json(
            tmp / "composite.json",
            {
                **meta,
                "params": dataclasses.asdict(params),
                "pieces": pieces,
                "sources": [str(s.image_path) for s in samples],
            },
        )
    return {"out_dir": str(out_dir), "images": count, "fruit": total, "pieces": pieces}
