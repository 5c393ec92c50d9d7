"""Fitting a bundle's judge of candidates on images with per-fruit truth (synthetic scenes, or
real sets with fruit boxes or outlines): the logistic judge
(:mod:`~litchi_torch.recognition.judge.logistic`, :func:`fit_bundle_logistic_judge`) or the CNN
judge (:mod:`~litchi_torch.recognition.judge.cnn`, :func:`fit_bundle_cnn_judge`, which needs torch).

Every image is recognised as at inference, with the recogniser's options (fruit size and aspect,
estimated or given): the judge learns the candidates that inference will see. A candidate is a
fruit when its square ``(x - r, y - r, x + r, y + r)``, clipped to the image as every fruit label
is, overlaps a true fruit box at IoU >= 0.5: the rule the fruit metrics count by.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np

from litchi_torch.data.annotations import Sample
from litchi_torch.errors import DataError, InputError
from litchi_torch.io import read_image
from litchi_torch.recognition.judge.logistic import LogisticJudge
from litchi_torch.runtime.candidates import CandidateView
from litchi_torch.runtime.recognizer import Recognizer
from litchi_torch.training.judge.logistic import fit_logistic_judge

T = TypeVar("T")

__all__ = [
    "MATCH_IOU",
    "FittedCnnJudge",
    "CnnSamples",
    "fit_bundle_cnn_judge",
    "fit_bundle_logistic_judge",
    "cnn_samples",
    "logistic_samples",
    "soft_labels",
    "view_cnn_samples",
]

#: A candidate is a fruit at this IoU with a true fruit box.
MATCH_IOU = 0.5


def _view_and_truth(recognizer: Recognizer, sample: Sample) -> tuple[CandidateView, np.ndarray] | None:
    """The image's candidates as ``recognizer`` sees them, and its true fruit boxes ``(F, 4)`` in
    working px; ``None`` when the sample has no per-fruit truth."""
    got = _views_and_truth(recognizer, sample)
    return None if got is None else got[0]


def _views_and_truth(
    recognizer: Recognizer, sample: Sample, shares: Sequence[float] = (1.0,)
) -> list[tuple[CandidateView, np.ndarray]] | None:
    """:func:`_view_and_truth` at each of ``shares`` of the fruit size (the small-fruit pass's
    enlarged images: :meth:`~litchi_torch.runtime.recognizer.Recognizer.image_candidates`), the
    image read and its size estimated once; ``None`` when the sample has no per-fruit truth."""
    from litchi_torch.evaluation.recognition_eval import fruit_truth_boxes

    boxes = fruit_truth_boxes(sample)
    if boxes is None:
        return None
    image = read_image(sample.image_path)
    image_cfg = recognizer.image_config(image)
    got = []
    for share in shares:
        view = recognizer.image_candidates(image, share, image_cfg)
        sx, sy = view.scales
        # Input px to working px: pixel centres map as x_w + 0.5 = (x + 0.5) s.
        got.append((view, (np.asarray(boxes, np.float64).reshape(-1, 4) + 0.5) * (sx, sy, sx, sy) - 0.5))
    return got


def _best_truth(xyr: np.ndarray, truth: np.ndarray, image_size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Each circle's best IoU with a true box (its square, clipped to the ``(h, w)`` image, against
    the boxes) and that box's index.

    Clipped, because a fruit label is (:func:`~litchi_torch.recognition.labels.fruit_labels`): a
    circle on a fruit cut by the image's edge reaches past it, and unclipped it would be taught as
    no fruit where its label counts as one.
    """
    from litchi_torch.evaluation.metrics import box_iou
    from litchi_torch.recognition.labels import clip_boxes

    x, y, r = np.asarray(xyr, np.float64).reshape(-1, 3).T
    if not len(truth) or not len(x):
        return np.zeros(len(x)), np.zeros(len(x), np.int64)
    iou = box_iou(clip_boxes(np.column_stack([x - r, y - r, x + r, y + r]), image_size), truth)
    return iou.max(1), iou.argmax(1)


def _collect(
    samples: Sequence[Sample],
    make: Callable[[Sample], T | None],
    what: str,
    progress: Callable[[str], None] | None,
    line: Callable[[T], str],
) -> list[T]:
    """``make(sample)`` for every sample that has per-fruit truth (``make`` returns ``None`` for the
    others), with a progress line each; ``what`` names the judge in the error.

    Raises:
        DataError: no sample has per-fruit truth.
    """
    got = []
    for k, sample in enumerate(samples):
        one = make(sample)
        if one is None:
            continue
        got.append(one)
        if progress:
            progress(f"[{k + 1}/{len(samples)}] {sample.image_path.name}: {line(one)}")
    if not got:
        raise DataError(
            f"no image has per-fruit truth (fruit boxes, outlines or synthetic scenes); the {what} needs it"
        )
    return got


def _options(recognizer: Recognizer) -> dict[str, object]:
    """The recogniser options a judge was fitted with, for its summary."""
    ic = recognizer.cfg.image
    return {
        "fruit_diameter": "auto" if ic.estimate_fruit_diameter else ic.fruit_diameter_px,
        "fruit_aspect": "auto" if ic.estimate_fruit_aspect else ic.fruit_aspect,
        "fusion": recognizer.fusion,
        **dataclasses.asdict(recognizer.search),
    }


def logistic_samples(recognizer: Recognizer, sample: Sample) -> tuple[np.ndarray, np.ndarray] | None:
    """One image's candidate features ``(N, 14)`` and labels ``(N,)`` (1 = a fruit), or ``None``
    when the sample has no per-fruit truth."""
    got = _view_and_truth(recognizer, sample)
    if got is None:
        return None
    view, truth = got
    best, _ = _best_truth(view.cands.xyr, truth, view.work.shape[:2])
    return recognizer.finder.features(view.cands, view.maps), (best >= MATCH_IOU).astype(np.float64)


@dataclass(frozen=True)
class CnnSamples:
    """One image's training crops for the CNN judge (:mod:`~litchi_torch.recognition.judge.cnn`).

    Attributes:
        crops: ``float32 (N, CHANNELS, CROP, CROP)``
            (:func:`~litchi_torch.recognition.judge.cnn.candidate_crops`).
        overlaps: ``(N,)`` the best IoU of the crop's circle (its square, clipped to the image)
            with a true fruit box (0 where the image has no fruit).
        targets: ``(N, 4)`` the correction onto the best-overlapping fruit, and its box's aspect.
        candidates: how many of the N crops are the image's candidates (the rest are second looks).
    """

    crops: np.ndarray
    overlaps: np.ndarray
    targets: np.ndarray
    candidates: int

    @property
    def labels(self) -> np.ndarray:
        """``(N,)`` 1 where the overlap is at least :data:`MATCH_IOU` (a fruit), else 0."""
        return (self.overlaps >= MATCH_IOU).astype(np.float64)

    @property
    def has_target(self) -> np.ndarray:
        """``(N,)`` whether the overlap is at least :data:`TARGET_IOU` (else the correction is not
        learned: no fruit is near)."""
        return self.overlaps >= TARGET_IOU


#: A circle learns its correction when it overlaps a fruit at least this much.
TARGET_IOU = 0.25
#: Second looks: each candidate near a fruit gives one circle on that fruit, moved by this much
#: (standard deviation of the centre in radii, and of the log radius).
SECOND_LOOK_JITTER = 0.12
#: IoU-aware labels (``fit-judge --soft-labels``): a crop's fruit target rises linearly from 0 at
#: the first IoU with its best fruit to 1 at the second, and is 0.5 at :data:`MATCH_IOU`.
SOFT_LABEL_RAMP = (0.35, 0.65)


def soft_labels(overlaps: np.ndarray) -> np.ndarray:
    """``(N,)`` fruit targets in [0, 1] from crops' best IoU with a true fruit (:data:`SOFT_LABEL_RAMP`):
    a circle a little off its fruit is neither taught plainly fruit nor plainly none, so the judge
    may order the circles of one fruit by how well they sit on it."""
    lo, hi = SOFT_LABEL_RAMP
    return np.clip((np.asarray(overlaps, np.float64) - lo) / (hi - lo), 0.0, 1.0)


def cnn_samples(recognizer: Recognizer, sample: Sample, rng: np.random.Generator) -> CnnSamples | None:
    """The crops the judge learns from on one image, or ``None`` when it has no per-fruit truth
    (:func:`view_cnn_samples` of its candidates as ``recognizer`` sees them)."""
    got = _view_and_truth(recognizer, sample)
    return None if got is None else view_cnn_samples(*got, rng)


def view_cnn_samples(
    view: CandidateView, truth: np.ndarray, rng: np.random.Generator, extra: np.ndarray | None = None
) -> CnnSamples:
    """The crops the judge learns from on one image's view, with true fruit boxes ``truth`` ``(F, 4)``
    in working px, and ``extra`` ``(K, 3)`` candidates beside the view's (its centre map's peaks).

    Every candidate gives a crop (a first look). Every candidate near a fruit (IoU >=
    :data:`TARGET_IOU`) also gives a second look: a crop of a circle on that fruit, jittered by
    :data:`SECOND_LOOK_JITTER`, as the corrected candidate will be at inference.
    """
    from litchi_torch.recognition.judge.cnn import box_circles, candidate_crops, circle_targets

    first = view.cnn_xyr.astype(np.float64)
    if extra is not None:
        first = np.vstack([first, extra])
    size = view.work.shape[:2]
    best, which = _best_truth(first, truth, size)
    near = np.flatnonzero(best >= TARGET_IOU)
    fx, fy, fr = box_circles(truth[which[near]]).T
    jitter = rng.normal(0.0, SECOND_LOOK_JITTER, (len(near), 3))
    second = np.column_stack([fx + jitter[:, 0] * fr, fy + jitter[:, 1] * fr, fr * np.exp(jitter[:, 2])])
    xyr = np.concatenate([first, second])
    best2, which2 = _best_truth(second, truth, size)
    best, which = np.concatenate([best, best2]), np.concatenate([which, which2])
    targets = circle_targets(xyr, truth[which]) if len(truth) else np.zeros((len(xyr), 4))
    return CnnSamples(candidate_crops(view.work, view.union, xyr), best, targets, len(first))


def fit_bundle_logistic_judge(
    recognizer: Recognizer,
    samples: Sequence[Sample],
    threshold: float = 0.2,
    l2: float = 1.0,
    progress: Callable[[str], None] | None = None,
) -> LogisticJudge:
    """Fit a logistic judge on the candidates of ``samples`` as ``recognizer`` sees them.

    Raises:
        DataError: no sample has per-fruit truth, or no candidate is (or every one is) a fruit.
    """
    got = _collect(
        samples,
        lambda sample: logistic_samples(recognizer, sample),
        "logistic judge",
        progress,
        lambda one: f"{len(one[1])} candidates, {int(one[1].sum())} fruit",
    )
    used = len(got)
    X, y = np.concatenate([g[0] for g in got]), np.concatenate([g[1] for g in got])
    if not 0 < y.sum() < len(y):
        raise DataError(
            f"of {len(y)} candidates on {used} images, {int(y.sum())} are fruit: the logistic judge needs both kinds"
        )
    judge = fit_logistic_judge(X, y, l2=l2, threshold=threshold)
    p = judge.probability(X)
    summary = {
        "images": used,
        "candidates": int(len(y)),
        "fruit": int(y.sum()),
        "l2": l2,
        "auc": _auc(p, y),
        "kept_share": float(np.mean(p >= threshold)),
        **_options(recognizer),
    }
    return dataclasses.replace(judge, **recognizer.search.judge_record(), summary=summary)


def _auc(score: np.ndarray, label: np.ndarray) -> float:
    """Area under the ROC curve: the chance that a fruit scores above a non-fruit (ties half)."""
    order = np.argsort(score, kind="stable")
    ranks = np.empty(len(score))
    s = score[order]
    # Average ranks over ties.
    _, start, counts = np.unique(s, return_index=True, return_counts=True)
    for a, c in zip(start, counts):
        ranks[order[a : a + c]] = a + (c + 1) / 2.0
    pos = label > 0
    n_pos, n_neg = int(pos.sum()), int((~pos).sum())
    return float((ranks[pos].sum() - n_pos * (n_pos + 1) / 2.0) / (n_pos * n_neg))


@dataclass(frozen=True)
class FittedCnnJudge:
    """A fitted CNN judge (:func:`fit_bundle_cnn_judge`).

    Attributes:
        model: its ONNX bytes (:func:`~litchi_torch.training.judge.cnn_net.export_cnn_judge_net`).
        summary: what it was fitted on (images, crops, fruit, AUC of the first look on its own
            candidates, options).
        centre_map: its centre map's ONNX bytes
            (:func:`~litchi_torch.training.judge.centre_net.export_centre_net`), or ``None`` when fitted
            without one.
    """

    model: bytes
    summary: dict[str, object]
    centre_map: bytes | None = None


def fit_bundle_cnn_judge(
    recognizer: Recognizer,
    samples: Sequence[Sample],
    epochs: int = 40,
    seed: int = 0,
    progress: Callable[[str], None] | None = None,
    augment: bool = False,
    centre_map: bool = False,
    fine_scale: float = 0.0,
    networks: int = 1,
    enlarged_views: float = 0.0,
    soft: bool = False,
) -> FittedCnnJudge:
    """Fit a CNN judge on the candidates of ``samples`` as ``recognizer`` sees them (needs torch);
    ``augment`` varies the crops' colours and sharpness while fitting
    (:func:`~litchi_torch.training.judge.cnn_net.fit_cnn_judge_net`).

    With ``networks`` > 1 that many networks are fitted on the same crops, from seeds ``seed``,
    ``seed + 1``, ..., and judge as one (:class:`~litchi_torch.training.judge.cnn_net.CnnJudgeEnsemble`);
    the first is the network a single network's fit gives.

    With ``centre_map`` a centre map (:mod:`~litchi_torch.recognition.judge.centres`) is fitted first
    on the same working images and their fruit, and the judge then learns from its peaks too, as
    it will judge them at inference; ``fine_scale`` is its fine pass's enlargement (0: none,
    :func:`~litchi_torch.recognition.judge.centres.centre_circles`).

    With ``enlarged_views`` (a share of the fruit size, 0 = none) the judge also learns from every
    image enlarged so that such a fruit is the window across, as the small-fruit pass
    (``recognition.judge.small_fruit_pass``) shows it at inference: its candidates and the centre map's
    peaks there (the map itself is fitted on the first pass alone). Without the pass at
    inference it is a scale augmentation (``fit-judge``'s default, ``--enlarged-views``).

    With ``soft`` the judge learns IoU-aware targets (:func:`soft_labels`) in place of the 0 / 1
    labels; its AUC and fruit count still read the labels.

    Raises:
        DataError: no sample has per-fruit truth, or no crop is (or every one is) a fruit.
    """
    from litchi_torch.training.judge.cnn_net import CnnJudgeEnsemble, export_cnn_judge_net, fit_cnn_judge_net

    if networks < 1:
        raise InputError(f"a CNN judge needs at least one network, got {networks}")
    rng = np.random.default_rng(seed)
    centres = None
    shares = (1.0, enlarged_views) if enlarged_views else (1.0,)
    per_image = _collect(
        samples,
        lambda sample: _light(_views_and_truth(recognizer, sample, shares)),
        "CNN judge",
        progress,
        lambda views: f"{sum(len(v.cnn_xyr) for v, _ in views)} candidates, {len(views[0][1])} fruit",
    )
    # Every image's first pass, then (with enlarged views) every image's enlarged one.
    views = [[one[k] for one in per_image] for k in range(len(shares))]
    extras: list[np.ndarray | None] = [None] * len(per_image) * len(shares)
    if centre_map:
        extras, centres = _fit_centres(views, recognizer.work_cfg.image.fruit_diameter_px, seed, fine_scale, progress)
    got = [view_cnn_samples(view, truth, rng, extra) for (view, truth), extra in zip(sum(views, []), extras)]
    crops = np.concatenate([g.crops for g in got])
    labels = np.concatenate([g.labels for g in got])
    first = np.concatenate([np.arange(len(g.labels)) < g.candidates for g in got])
    if not 0 < labels.sum() < len(labels):
        raise DataError(
            f"of {len(labels)} crops on {len(per_image)} images, {int(labels.sum())} are fruit: "
            "the CNN judge needs both kinds"
        )
    targets, has_target = np.concatenate([g.targets for g in got]), np.concatenate([g.has_target for g in got])
    taught = soft_labels(np.concatenate([g.overlaps for g in got])) if soft else labels
    nets = []
    for k in range(networks):
        said = (
            progress
            if progress is None or networks == 1
            else (lambda m, k=k: progress(f"network {k + 1}/{networks}: {m}"))
        )
        try:
            nets.append(
                fit_cnn_judge_net(
                    crops, taught, targets, has_target, epochs=epochs, seed=seed + k, augment=augment, progress=said
                )
            )
        except InputError as err:
            raise DataError(str(err)) from None
    net = nets[0] if networks == 1 else CnnJudgeEnsemble(nets).eval()
    logit = _logits(net, crops, np.flatnonzero(first))
    summary = {
        "kind": "cnn",
        "images": len(per_image),
        "candidates": int(first.sum()),
        "fruit": int(labels[first].sum()),
        "crops": int(len(labels)),
        "epochs": epochs,
        "seed": seed,
        "networks": networks,
        "augment": augment,
        "auc": _auc(logit, labels[first]),
        "centre_map": centre_map,
        "fine_scale": fine_scale if centre_map else 0.0,
        "enlarged_views": enlarged_views,
        "soft_labels": soft,
        **_options(recognizer),
    }
    return FittedCnnJudge(export_cnn_judge_net(net), summary, centres)


#: Crops per batch when a fitted CNN judge judges the crops it was fitted on (for its AUC).
LOGIT_BATCH = 4096


def _logits(net: Any, crops: np.ndarray, index: np.ndarray, batch: int = LOGIT_BATCH) -> np.ndarray:
    """``(len(index),)`` the fruit logits of a torch network for ``crops[index]``, ``batch`` crops at
    a time: all at once, a large fit's crops (with enlarged views, several times the usual) would
    need many GB of memory."""
    import torch

    out = []
    with torch.no_grad():
        for start in range(0, len(index), batch):
            out.append(net(torch.from_numpy(crops[index[start : start + batch]]))[:, 0].numpy())
    return np.concatenate(out) if out else np.zeros(0, np.float32)


def _light(got: list[tuple[CandidateView, np.ndarray]] | None) -> list[tuple[CandidateView, np.ndarray]] | None:
    """Views without their per-classifier maps (the judge reads the union only), kept for a second pass."""
    return None if got is None else [(dataclasses.replace(view, maps={}), truth) for view, truth in got]


def _fit_centres(
    views: list[list[tuple[CandidateView, np.ndarray]]],
    diameter_px: float,
    seed: int,
    fine_scale: float,
    progress: Callable[[str], None] | None,
) -> tuple[list[np.ndarray], bytes]:
    """Fit a centre map on the first list of views' working images and fruit; returns its peaks
    ``(K, 3)`` on each view of every list, in order, with its fine pass's
    (:func:`~litchi_torch.recognition.judge.centres.centre_circles`), and its ONNX bytes."""
    import torch

    from litchi_torch.recognition.judge.centres import centre_circles
    from litchi_torch.training.judge.centre_net import export_centre_net, fit_centre_net

    try:
        net = fit_centre_net(
            [(v.work, v.union, truth) for v, truth in views[0]], diameter_px, seed=seed, progress=progress
        )
    except InputError as err:
        raise DataError(str(err)) from None

    def run(x: np.ndarray) -> np.ndarray:
        return net(torch.from_numpy(x))[0].numpy()

    with torch.no_grad():
        peaks = [centre_circles(run, v.work, v.union, diameter_px, fine_scale=fine_scale) for v, _ in sum(views, [])]
    if progress:
        progress(f"centre map: {sum(map(len, peaks))} peaks on {len(peaks)} images")
    return peaks, export_centre_net(net)
