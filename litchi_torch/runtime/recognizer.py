"""Fruit and cluster recognition with an exported bundle: onnxruntime + numpy + OpenCV, no torch.

Scale. The paper works where a fruit is about 40 px across (section 2.3) and every pixel constant
(window, dilation, radii, merge and cluster distances) is given there. Rather than rebuilding the
graph for another fruit size, the image is resized so that the expected fruit diameter becomes the
bundle's window: ``scale = fit(working size) * window / fruit_diameter_px``. All constants then hold
as in the paper, and results are mapped back to the pixels of the image the user passed in.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ..bundle import GRAPH, Manifest, read_manifest
from ..config import Config
from ..errors import BundleError, InputError
from ..features.names import FEATURE_NAMES
from ..io import check_rgb_uint8
from ..recognition import Circle, Cluster, cluster_fruit, find_circles, fuse_or, fuse_vote, upsample_to
from ..recognition.image_circles import image_circle_candidates
from .session import make_session

__all__ = ["FUSIONS", "Recognition", "Recognizer", "working_scale"]

FUSIONS = ("or", "vote", "learned")


def working_scale(width: int, height: int, cfg: Config) -> float:
    """Resize factor from an input image to the graph's input (see the module docstring)."""
    ic = cfg.image
    fit = min(ic.working_width / width, ic.working_height / height)
    return fit * cfg.features.window / ic.fruit_diameter_px


@dataclass
class Recognition:
    """Recognition of one image, in the pixels of the image that was passed in.

    Attributes:
        fruit: fused fruit circles; ``sources`` names the classifiers that found each.
        clusters: A / B / C clusters; ``members`` index ``fruit``.
        per_classifier: each classifier's own circles (for overlays and ablations).
        scale: input px -> working px factor.
        timing_ms: time per stage.
    """

    fruit: list[Circle]
    clusters: list[Cluster]
    per_classifier: dict[str, list[Circle]]
    scale: float
    image_size: tuple[int, int]
    fusion: str
    timing_ms: dict[str, float] = field(default_factory=dict)
    working: dict[str, Any] = field(default_factory=dict, repr=False)


def _px_to_input(v: float, scale: float) -> float:
    """A working-px coordinate in input px (pixel centres: x_in + 0.5 = (x_work + 0.5) / scale)."""
    return (v + 0.5) / scale - 0.5


def _to_input(circle: Circle, scale: float) -> Circle:
    """A working-px circle (and its mask extent, if any) in input px."""
    extent = None if circle.extent is None else tuple(_px_to_input(v, scale) for v in circle.extent)
    return dataclasses.replace(
        circle, x=_px_to_input(circle.x, scale), y=_px_to_input(circle.y, scale), r=circle.r / scale, extent=extent
    )


class Recognizer:
    """Loads a bundle once and recognises fruit and clusters in RGB images.

    Args:
        bundle: the model bundle folder.
        threads: onnxruntime intra-op threads (1 is the embedded figure).
        fusion: ``or`` (the paper's, at label level), ``vote`` or ``learned``; default from the bundle.
        fruit_diameter_px: expected fruit diameter at the working size; default from the bundle.
        circle_method: override ``recognition.circle_method`` (``distance`` or ``hough``).
        classifiers: the classifiers whose labels are fused (default all four); one name gives that
            classifier alone, for ablations.

    Raises:
        BundleError: the bundle is missing, of another version, or has no learned fusion when asked.
    """

    def __init__(
        self,
        bundle: str | Path,
        threads: int = 1,
        fusion: str | None = None,
        fruit_diameter_px: float | None = None,
        circle_method: str | None = None,
        classifiers: list[str] | tuple[str, ...] | None = None,
    ) -> None:
        self.bundle = Path(bundle)
        self.manifest: Manifest = read_manifest(bundle, FEATURE_NAMES)
        cfg = self.manifest.config
        if fruit_diameter_px is not None:
            cfg = cfg.with_fruit_diameter(fruit_diameter_px)
        if circle_method is not None:
            if circle_method not in ("distance", "hough", "image"):
                raise InputError(f"circle method must be 'distance', 'hough' or 'image', got '{circle_method}'")
            cfg = dataclasses.replace(cfg, recognition=dataclasses.replace(cfg.recognition, circle_method=circle_method))
        self.fusion = fusion or cfg.classifiers.fusion
        if self.fusion not in FUSIONS:
            raise InputError(f"fusion must be one of {', '.join(FUSIONS)}, got '{self.fusion}'")
        if self.fusion == "learned" and not self.manifest.training.get("fusion_tiles", {}).get("fit"):
            raise BundleError(f"{bundle} has no learned fusion (it was trained without pixel masks); use --fusion or|vote")
        names = list(self.manifest.classifiers)
        self.classifiers = list(classifiers or names)
        unknown = sorted(set(self.classifiers) - set(names))
        if unknown or not self.classifiers:
            raise InputError(f"classifiers must be some of {names}, got {self.classifiers}")
        self.cfg = cfg
        # Post-processing runs on the rescaled image, where a fruit is `window` px across.
        self.work_cfg = cfg.with_fruit_diameter(float(cfg.features.window))
        self.session = make_session(Path(bundle) / GRAPH, threads)

    def working_image(self, image: np.ndarray) -> tuple[np.ndarray, float]:
        """The image resized so that a fruit is ``features.window`` px across, and that scale."""
        image = check_rgb_uint8(image)
        h, w = image.shape[:2]
        scale = working_scale(w, h, self.cfg)
        size = (max(1, round(w * scale)), max(1, round(h * scale)))
        window = self.cfg.features.window
        if min(size) < window:
            raise InputError(
                f"image of {w}x{h} px becomes {size[0]}x{size[1]} px at the working scale, smaller than the "
                f"{window}x{window} px window: pass a smaller --fruit-diameter or a larger image"
            )
        interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
        work = cv2.resize(image, size, interpolation=interp) if size != (w, h) else image
        return work, scale

    def probability_maps(self, work: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Run the graph on a working image: ``probs (4, h, w)`` and ``fused (h, w)`` on the feature grid."""
        x = np.ascontiguousarray(work.transpose(2, 0, 1)[None], dtype=np.float32) / np.float32(255.0)
        probs, fused = self.session.run(None, {"rgb": x})
        return probs[0], fused[0, 0]

    def recognise(self, image: np.ndarray, keep_maps: bool = False) -> Recognition:
        """Fruit circles and clusters of one ``uint8 (H, W, 3)`` RGB image (input pixel coordinates)."""
        t0 = time.perf_counter()
        work, scale = self.working_image(image)
        probs, fused = self.probability_maps(work)
        t1 = time.perf_counter()
        cfg, fc = self.work_cfg, self.work_cfg.features
        work_hw = work.shape[:2]
        names = self.manifest.classifiers
        maps = {}
        per: dict[str, list[Circle]] = {}
        if self.fusion == "learned":
            maps["learned"] = upsample_to(fused, work_hw, window=fc.window, stride=fc.stride)
        else:
            for k, name in enumerate(names):
                if name in self.classifiers:
                    maps[name] = upsample_to(probs[k], work_hw, window=fc.window, stride=fc.stride)
        cands = None
        if cfg.recognition.circle_method == "image":
            # The image's own circles, searched once where any map says fruit, shared by the masks.
            region = np.max(list(maps.values()), axis=0) > cfg.classifiers.probability_threshold
            cands = image_circle_candidates(work, cfg, region)
        if self.fusion == "learned":
            fruit = find_circles(maps["learned"], cfg, source="learned", candidates=cands)
        else:
            for name, prob in maps.items():
                per[name] = find_circles(prob, cfg, source=name, candidates=cands)
            merge = cfg.px(cfg.recognition.merge_distance_px)
            fruit = fuse_or(per, merge) if self.fusion == "or" else fuse_vote(per, merge, cfg.classifiers.vote_min)
        clusters_work = cluster_fruit(fruit, work_hw, cfg.px(cfg.recognition.cluster_distance_px))
        if cfg.recognition.label_source == "circle":
            # The mask boxes were for the cluster boxes only; the fruit labels are the circles' squares.
            fruit = [dataclasses.replace(c, extent=None) for c in fruit]
            per = {k: [dataclasses.replace(c, extent=None) for c in v] for k, v in per.items()}
        t2 = time.perf_counter()
        h, w = image.shape[:2]
        fruit_in = [_to_input(c, scale) for c in fruit]
        clusters = [
            dataclasses.replace(cl, box=_box_to_input(cl.box, scale, w, h)) for cl in clusters_work
        ]
        result = Recognition(
            fruit=fruit_in,
            clusters=clusters,
            per_classifier={k: [_to_input(c, scale) for c in v] for k, v in per.items()},
            scale=scale,
            image_size=(w, h),
            fusion=self.fusion,
            timing_ms={"graph": (t1 - t0) * 1e3, "postprocess": (t2 - t1) * 1e3},
        )
        if keep_maps:
            result.working = {"maps": maps, "probs": probs, "fused": fused}
        return result


def _box_to_input(box: tuple[float, float, float, float], scale: float, width: int, height: int) -> tuple[float, float, float, float]:
    x1, y1, x2, y2 = (_px_to_input(v, scale) for v in box)
    return (max(0.0, x1), max(0.0, y1), min(width - 1.0, x2), min(height - 1.0, y2))
