"""Fusion of the classifiers' fruit maps and of their labels on a working image.

The graph gives one fruit probability map per classifier and the learned fusion's map. Candidate
searches read the maps' union (their element-wise maximum); the labels come from each map's own
circles fused at label level (``or``, the paper's, or ``vote``), from the learned map alone
(``learned``), or from the judge of candidates alone on the union (``judge``).
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from litchi_torch.config import Config
from litchi_torch.recognition import Circle, find_circles, fuse_or, fuse_vote
from litchi_torch.recognition.judge.cnn import CnnJudge
from litchi_torch.recognition.judge.files import Judge

__all__ = [
    "AUTO",
    "FUSIONS",
    "OLD_FUSIONS",
    "fruit_region",
    "fuse_labels",
    "fusion_name",
    "resolve_fusion",
    "union_map",
]

FUSIONS = ("or", "vote", "learned", "judge", "detector")
#: The default fusion's name: see :func:`resolve_fusion`.
AUTO = "auto"
#: Fusions under the names of earlier versions (old: new).
OLD_FUSIONS = {"scored": "judge"}


def fusion_name(fusion: str) -> str:
    """``fusion`` under its current name: an earlier version's (:data:`OLD_FUSIONS`) mapped, any other kept."""
    return OLD_FUSIONS.get(fusion, fusion)


def resolve_fusion(fusion: str, judge: Judge | None, cfg: Config, has_detector: bool = False) -> str:
    """The fusion ``fusion`` names: itself, or for :data:`AUTO` ``judge`` when ``judge`` is a CNN
    judge and ``cfg``'s circles are the image's, else ``detector`` when the bundle has a detector,
    else ``cfg``'s own (``classifiers.fusion``).

    Why: judging alone, a CNN judge finds fruit and places them better than the classifiers' labels
    do, and on held-out photographs better than the detector too (which fits in minutes rather
    than hours and runs several times faster); the detector in turn finds more fruit than the
    label fusions. The logistic judge stays behind the label fusion; the mask-only circle methods
    give a judge nothing to judge.
    """
    if fusion != AUTO:
        return fusion
    if isinstance(judge, CnnJudge) and cfg.recognition.circle_method == "image":
        return "judge"
    if has_detector:
        return "detector"
    return cfg.classifiers.fusion


def union_map(maps: dict[str, np.ndarray]) -> np.ndarray:
    """``(h, w)``: the element-wise maximum of the ``(h, w)`` maps (not ``np.max`` over a stacked
    copy of them, which moves 4x the memory)."""
    return functools.reduce(np.maximum, maps.values())


def fruit_region(union: np.ndarray, cfg: Config) -> np.ndarray:
    """``bool (h, w)``: where the union of the maps (:func:`union_map`) says fruit, above
    ``classifiers.probability_threshold``."""
    return union > cfg.classifiers.probability_threshold


def fuse_labels(
    maps: dict[str, np.ndarray],
    union: np.ndarray,
    candidates: np.ndarray | None,
    cfg: Config,
    fusion: str,
) -> tuple[list[Circle], dict[str, list[Circle]]]:
    """The fused fruit circles of a working image, and each classifier's own (empty unless the
    fusion is at label level), in working px.

    Args:
        maps: the fruit maps in use, ``(h, w)`` each: ``learned`` alone for that fusion, else one
            per classifier.
        union: their union (:func:`union_map`).
        candidates: the circles the masks take, in the order they take them (the image method's,
            :class:`~litchi_torch.runtime.candidates.CandidateFinder`), or ``None`` for the
            mask-only circle methods.
        cfg: the configuration at the working size.
        fusion: one of :data:`FUSIONS` but ``detector`` (which reads no classifier map).
    """
    per: dict[str, list[Circle]] = {}
    if fusion == "learned":
        return find_circles(maps["learned"], cfg, source="learned", candidates=candidates), per
    if fusion == "judge":
        # One label set, the judge's: the logistic judge's features read every map, so no mask
        # must also hold the disk; the union of the maps gives the fruit's mask boxes. A judge's
        # circles sit on their fruit, so the same-circle merge would mostly join small touching
        # fruit: it is off unless the configuration asks for it.
        judge_cfg = dataclasses.replace(
            cfg,
            recognition=dataclasses.replace(
                cfg.recognition, candidates=dataclasses.replace(cfg.recognition.candidates, min_fill=0.0)
            ),
        )
        fruit = find_circles(union, judge_cfg, source="judge", candidates=candidates, merge=cfg.recognition.judge.merge)
        return fruit, per
    for name, prob in maps.items():
        per[name] = find_circles(prob, cfg, source=name, candidates=candidates)
    merge = cfg.px(cfg.recognition.merge_distance_px)
    fruit = fuse_or(per, merge) if fusion == "or" else fuse_vote(per, merge, cfg.classifiers.vote_min)
    return fruit, per
