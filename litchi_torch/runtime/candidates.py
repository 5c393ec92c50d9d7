"""The candidate circles of a working image, given its fruit maps, in the order the masks take them.

Without a judge of candidates, they are the image searches' circles where any map says fruit
(:func:`~litchi_torch.recognition.candidates.image_circle_candidates`). With one, every blob the
searches find where the union of the maps exceeds the judge's region threshold (no rim test) is
judged: the logistic judge orders and drops them; a CNN judge also judges a grid of expected-size
circles and its centre map's peaks, moves every circle onto its fruit and, with the small-fruit
pass, adds the small fruit it finds on the image enlarged.

:class:`CandidateSearch` says where a judge's candidates are searched: as the judge was fitted,
or as a fit asks (:meth:`~litchi_torch.runtime.recognizer.Recognizer.with_search`).
:class:`CandidateFinder` finds them. Circles are ``(x, y, r)`` rows in working px, with the
judge's probability (and a CNN judge's box aspect, width / height) as further columns.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from litchi_torch.config import Config
from litchi_torch.errors import InputError
from litchi_torch.recognition import image_circle_candidates
from litchi_torch.recognition.candidates import CandidateSet, candidate_set
from litchi_torch.recognition.judge.cnn import CnnJudge, grid_candidates
from litchi_torch.recognition.judge.files import Judge
from litchi_torch.recognition.judge.logistic import candidate_features
from litchi_torch.runtime.coordinates import rescale_circles, working_image
from litchi_torch.runtime.fusion import fruit_region, union_map

__all__ = [
    "CandidateFinder",
    "CandidateSearch",
    "CandidateView",
    "default_search",
    "cnn_circles",
    "judge_config",
    "with_radius_min",
]


@dataclass(frozen=True)
class CandidateSearch:
    """Where a judge's candidates are searched on a working image.

    Attributes:
        region_threshold: the searches look where the union of the maps exceeds this, in [0, 1).
        radius_min_px: the image circles' smallest radius (``recognition.candidates.radius_min_px``,
            px at a 40 px fruit).
        grid_stride_px: the stride of a CNN judge's grid candidates (px at a 40 px fruit; 0 = none,
            :func:`~litchi_torch.recognition.judge.cnn.grid_candidates`).
        grid_region_threshold: the grid candidates stand where the union exceeds this, in [0, 1).

    Raises:
        InputError: a threshold outside [0, 1), or a grid stride neither 0 nor 5..200 px.
    """

    region_threshold: float
    radius_min_px: float
    grid_stride_px: float
    grid_region_threshold: float

    def __post_init__(self) -> None:
        for name in ("region_threshold", "radius_min_px", "grid_stride_px", "grid_region_threshold"):
            object.__setattr__(self, name, float(getattr(self, name)))
        grid = self.grid_stride_px
        if grid and not 5 <= grid <= 200:
            raise InputError(f"the grid candidates' stride must be 0 (none) or 5..200 px at a 40 px fruit, got {grid}")
        for what, value in (("candidates'", self.region_threshold), ("grid candidates'", self.grid_region_threshold)):
            if not 0 <= value < 1:
                raise InputError(f"the {what} region threshold must be in [0, 1), got {value}")

    def judge_record(self) -> dict[str, float]:
        """``{"region_threshold", "radius_min_px"}``: the search as a judge records it
        (:func:`~litchi_torch.recognition.judge.files.write_judge`)."""
        return {"region_threshold": self.region_threshold, "radius_min_px": self.radius_min_px}


def default_search(judge: Judge | None, cfg: Config) -> CandidateSearch:
    """The search a recogniser makes: the judge's own (``region_threshold``, a CNN judge's
    ``grid_stride_px``; the grid stands where the searches look), or without a judge inside the
    masks (``classifiers.probability_threshold``); the smallest radius is ``cfg``'s, which
    :func:`judge_config` gave the judge's."""
    region = judge.region_threshold if judge is not None else cfg.classifiers.probability_threshold
    grid = judge.grid_stride_px if isinstance(judge, CnnJudge) else 0.0
    return CandidateSearch(region, cfg.recognition.candidates.radius_min_px, grid, region)


def with_radius_min(cfg: Config, radius_min_px: float) -> Config:
    """``cfg`` whose image circles start at ``radius_min_px`` (px at a 40 px fruit).

    Raises:
        InputError: the radius is outside 1 px..``recognition.candidates.radius_max_px``.
    """
    r_max = cfg.recognition.candidates.radius_max_px
    if not 1 <= radius_min_px <= r_max:
        raise InputError(f"the candidates' smallest radius must be 1..{r_max:g} px, got {radius_min_px}")
    return dataclasses.replace(
        cfg,
        recognition=dataclasses.replace(
            cfg.recognition,
            candidates=dataclasses.replace(cfg.recognition.candidates, radius_min_px=float(radius_min_px)),
        ),
    )


def _is_set(overrides: dict[str, Any], path: str) -> bool:
    """Whether the nested ``overrides`` (``--set`` values) set the dotted key ``path``."""
    node: Any = overrides
    for part in path.split("."):
        if not isinstance(node, dict) or part not in node:
            return False
        node = node[part]
    return True


def judge_config(cfg: Config, judge: Judge | None, overrides: dict) -> Config:
    """``cfg`` as ``judge`` sees its candidates: from its ``radius_min_px`` and, for a CNN judge fitted
    with the small-fruit pass, with that pass, unless ``overrides`` (``--set``) give
    ``recognition.candidates.radius_min_px`` or ``small_fruit_pass``.

    Raises:
        InputError: the judge's radius is outside 1 px..the largest radius.
    """
    if (
        isinstance(judge, CnnJudge)
        and judge.small_fruit_pass
        and not _is_set(overrides, "recognition.judge.small_fruit_pass")
    ):
        cfg = dataclasses.replace(
            cfg,
            recognition=dataclasses.replace(
                cfg.recognition,
                judge=dataclasses.replace(cfg.recognition.judge, small_fruit_pass=judge.small_fruit_pass),
            ),
        )
    if judge is not None and not _is_set(overrides, "recognition.candidates.radius_min_px"):
        cfg = with_radius_min(cfg, judge.radius_min_px)
    return cfg


def cnn_circles(cands: CandidateSet, grid: np.ndarray, peaks: np.ndarray | None = None) -> np.ndarray:
    """``(N + M + K, 3)``: the circles a CNN judge judges, the searches' ``cands``, the ``(M, 3)``
    grid's, then the ``(K, 3)`` peaks of its centre map (:mod:`~litchi_torch.recognition.judge.centres`)."""
    return np.vstack([cands.xyr.reshape(-1, 3), grid, np.zeros((0, 3)) if peaks is None else peaks])


@dataclass(frozen=True)
class CandidateView:
    """An image's candidates as a judge of candidates sees them (:meth:`CandidateFinder.view`).

    Attributes:
        work: ``uint8 (h, w, 3)`` working image.
        maps: the fruit maps in use at its pixels.
        union: their element-wise maximum ``(h, w)``.
        cands: every candidate of the image searches, in working px.
        scales: input px -> working px ``(x, y)``.
        grid: ``(M, 3)`` a CNN judge's grid candidates (none when off).
    """

    work: np.ndarray
    maps: dict[str, np.ndarray]
    union: np.ndarray
    cands: CandidateSet
    scales: tuple[float, float]
    grid: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    @property
    def cnn_xyr(self) -> np.ndarray:
        """``(N + M, 3)``: the circles a CNN judge judges (:func:`cnn_circles`)."""
        return cnn_circles(self.cands, self.grid)


def _most_likely_first(first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """``(N + M, C)`` two lists of judged circles ``(x, y, r, p, ...)`` as one, most likely first;
    ties keep ``first``'s before ``second``'s and each list's own order."""
    rows = np.vstack([first, second])
    return rows[np.argsort(-rows[:, 3], kind="stable")]


class CandidateFinder:
    """Finds a working image's candidate circles, judged where a judge is in use.

    Args:
        judge: the bundle's judge of candidates in use, or ``None``.
        search: where its candidates are searched (:func:`default_search`).
        work_cfg: the recogniser's configuration at the working size, with the search's smallest
            radius (:func:`judge_config`, :func:`with_radius_min`).
        maps: a working image's fruit maps in use
            (:meth:`~litchi_torch.runtime.recognizer.Recognizer.maps`), for the small-fruit pass.
    """

    def __init__(
        self,
        judge: Judge | None,
        search: CandidateSearch,
        work_cfg: Config,
        maps: Callable[[np.ndarray], dict[str, np.ndarray]],
    ) -> None:
        self.judge, self.search, self.work_cfg, self.maps = judge, search, work_cfg, maps

    def candidate_set(self, work: np.ndarray, union: np.ndarray) -> CandidateSet:
        """Every candidate a judge sees on ``work``: searched where ``union`` exceeds the search's
        region threshold, no rim test. Below the masks' threshold, it also shows the judge fruit
        that the classifiers see only faintly."""
        return candidate_set(work, self.work_cfg, union > self.search.region_threshold, rim_test=False)

    def grid(self, union: np.ndarray) -> np.ndarray:
        """``(M, 3)`` grid candidates for a CNN judge, where ``union`` exceeds the search's grid
        region threshold; none when the stride is 0."""
        if not self.search.grid_stride_px:
            return np.zeros((0, 3))
        wc = self.work_cfg
        return grid_candidates(
            union, wc.image.fruit_diameter_px / 2, wc.px(self.search.grid_stride_px), self.search.grid_region_threshold
        )

    def centre_peaks(self, work: np.ndarray, union: np.ndarray) -> np.ndarray:
        """``(K, 3)`` the peaks of a CNN judge's centre map on ``work``; none without one."""
        if not isinstance(self.judge, CnnJudge) or self.judge.centre_map is None:
            return np.zeros((0, 3))
        return self.judge.centre_map.circles(work, union, self.work_cfg.image.fruit_diameter_px)

    def features(self, cands: CandidateSet, maps: dict[str, np.ndarray]) -> np.ndarray:
        """``(N, 14)`` the logistic judge's features of ``cands`` on ``maps``
        (:func:`~litchi_torch.recognition.judge.logistic.candidate_features`)."""
        cfg = self.work_cfg
        return candidate_features(
            cands, list(maps.values()), cfg.classifiers.probability_threshold, cfg.image.fruit_diameter_px / 2
        )

    def view(self, work: np.ndarray, maps: dict[str, np.ndarray], scales: tuple[float, float]) -> CandidateView:
        """Every candidate of ``work`` (input px -> working px ``scales``) as a judge sees them,
        with the working image and ``maps`` they were found on."""
        union = union_map(maps)
        return CandidateView(work, maps, union, self.candidate_set(work, union), scales, self.grid(union))

    def ordered(self, work: np.ndarray, maps: dict[str, np.ndarray], union: np.ndarray | None = None) -> np.ndarray:
        """The circles of ``work`` in the order the masks take them: ``(N, 3)`` in the searches' own
        order, or, with a judge, ``(N, 4)`` with its probability, most likely first and none below
        its threshold (a CNN judge has also moved each circle onto its fruit, and adds its box's
        aspect: ``(N, 5)``); the probability becomes the fruit's score. ``union``:
        :func:`~litchi_torch.runtime.fusion.union_map` of ``maps``, if already computed."""
        union = union_map(maps) if union is None else union
        if self.judge is None:
            return image_circle_candidates(work, self.work_cfg, fruit_region(union, self.work_cfg))
        cands = self.candidate_set(work, union)
        if isinstance(self.judge, CnnJudge):
            return self.judge.select(work, union, cnn_circles(cands, self.grid(union), self.centre_peaks(work, union)))
        features = self.features(cands, maps)
        keep = self.judge.order(features)
        return np.column_stack([cands.xyr[keep], self.judge.probability(features[keep])])

    def find(
        self,
        image: np.ndarray,
        image_cfg: Config,
        work: np.ndarray,
        maps: dict[str, np.ndarray],
        union: np.ndarray,
        scale: float,
    ) -> np.ndarray:
        """The circles the masks take, in the order they take them (:meth:`ordered`), with the
        small-fruit pass's among them when it is on (:meth:`small_fruit`).

        Args:
            image: the input image; image_cfg: its configuration
                (:func:`~litchi_torch.runtime.estimates.image_config`).
            work, maps, union: its working image at ``image_cfg`` (input px -> working px
                ``scale`` along x), the maps in use there and their union.
        """
        cands = self.ordered(work, maps, union)
        if not self.work_cfg.recognition.judge.small_fruit_pass:
            return cands
        return _most_likely_first(cands, self.small_fruit(image, image_cfg, scale))

    def small_fruit(self, image: np.ndarray, image_cfg: Config, scale: float) -> np.ndarray:
        """``(K, 5)`` the CNN judge's fruit ``(x, y, r, p, aspect)`` in ``image`` enlarged for small
        fruit (``recognition.judge.small_fruit_pass``), those under ``small_fruit_keep`` of the expected
        diameter and at least ``small_fruit_min_score`` likely, in the working px of the first pass
        (input px -> working px ``scale`` along x).

        Why: the judge and the maps know fruit near the working size, and find fewer of the small
        ones. Enlarged so that such a fruit is the window across, they look like the fruit the
        judge knows; the larger ones stay the first pass's, since at the enlarged size the judge
        sees parts of them.
        """
        rc = self.work_cfg.recognition.judge
        small_cfg = image_cfg.with_fruit_diameter(image_cfg.image.fruit_diameter_px * rc.small_fruit_pass)
        work, (small_scale, _) = working_image(image, small_cfg)
        found = self.ordered(work, self.maps(work))
        ratio = scale / small_scale  # the pass's px -> the first pass's (the same along y: the aspect is shared)
        keep = (found[:, 2] * ratio < rc.small_fruit_keep * self.work_cfg.image.fruit_diameter_px / 2) & (
            found[:, 3] >= rc.small_fruit_min_score
        )
        return rescale_circles(found[keep], ratio)
