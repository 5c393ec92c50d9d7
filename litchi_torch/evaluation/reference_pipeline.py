"""The practitioner's reference of ``litchi bench pipeline --reference``: the paper's decisions for one
stereo pair written with OpenCV and scikit-learn, as one would without this project.

Same pair, same calibration, the bundle's own fitted parameters: the ten features on the same 4 px
grid with ``cv2`` filters (``cvtColor``, ``boxFilter``, ``filter2D``; Tamura's definitions with the
hard arg-max and thresholds), the four classifiers as scikit-learn estimators holding the
bundle's parameters (``GaussianNB``, ``KNeighborsClassifier(metric="cosine")`` over its bank,
``MLPClassifier`` on each cell's 3x3 neighbourhood, ``LinearSVC``) predicting every cell, their
labels OR-ed, small blobs dropped and the mask closed with ``cv2`` morphology, ``cv2.HoughCircles``
for the fruit, ``DBSCAN`` with one sample per core for the paper's distance clusters, and
``cv2.matchTemplate`` along each cluster box's rows (always on R-G, blurred by the configured px,
without the runtime's checks). It is a yardstick of speed; its labels are close to, not equal to,
the bundle's (``tests/evaluation/test_reference_pipeline.py``).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from litchi_torch.config import Config
from litchi_torch.features.tamura_reference import REGULARITY_R, REGULARITY_RANGES

__all__ = ["ReferencePipeline", "reference_features"]

#: HoughCircles' accumulator threshold as a share of a full circle of the smallest radius; the paper's
#: imfindcircles sensitivity 0.97 (a share of 0.03) gives hundreds of circles on a plain cv2 mask.
_HOUGH_SHARE = 0.1
_PREWITT_H = np.array([[-1, 0, 1]] * 3, np.float32)
_PREWITT_V = np.array([[1, 1, 1], [0, 0, 0], [-1, -1, -1]], np.float32)


def _mean(x: np.ndarray, side: int) -> np.ndarray:
    """Mean of each ``side x side`` window, anchored so that window ``x`` covers ``x - side/2 .. x + side/2 - 1``."""
    return cv2.boxFilter(x, cv2.CV_32F, (side, side), borderType=cv2.BORDER_REFLECT)


def _shift(x: np.ndarray, dy: int, dx: int) -> np.ndarray:
    """``out[y, x] = x[y + dy, x + dx]`` with the border replicated."""
    h, w = x.shape
    ys = np.clip(np.arange(h) + dy, 0, h - 1)
    xs = np.clip(np.arange(w) + dx, 0, w - 1)
    return x[ys][:, xs]


def _texture_sums(g: np.ndarray, side: int, threshold: float, distance: int) -> dict[str, np.ndarray]:
    """Window means (``side`` px) of what the contrast, directionality and line-likeness need."""
    d = g - g.mean()
    d2 = d * d
    out = {f"m{k}": _mean(p, side) for k, p in ((1, d), (2, d2), (3, d2 * d), (4, d2 * d2))}
    dh, dv = cv2.filter2D(g, -1, _PREWITT_H), cv2.filter2D(g, -1, _PREWITT_V)
    w = (((np.abs(dh) + np.abs(dv)) / 2) >= threshold).astype(np.float32)
    n2 = dh * dh + dv * dv + 1e-12
    c2, s2 = (dv * dv - dh * dh) / n2, -2 * dh * dv / n2
    out |= {"w": _mean(w, side), "c2": _mean(w * c2, side), "s2": _mean(w * s2, side)}
    out |= {"c4": _mean(w * (c2 * c2 - s2 * s2), side), "s4": _mean(w * 2 * s2 * c2, side)}
    # Line-likeness: each edge pixel against its partners `distance` px along its own direction.
    diag = round(distance / math.sqrt(2))
    cos_sum, weight = np.zeros_like(g), np.zeros_like(g)
    for k, (oy, ox) in enumerate(((0, distance), (-diag, diag), (-distance, 0), (-diag, -diag))):
        share = np.maximum((c2, s2, -c2, -s2)[k], 0) ** 2 * w
        for sy, sx in ((oy, ox), (-oy, -ox)):
            wq = _shift(w, sy, sx)
            cos_sum += share * wq * (c2 * _shift(c2, sy, sx) + s2 * _shift(s2, sy, sx))
            weight += share * wq
    out |= {"lin_cos": _mean(cos_sum, side), "lin_w": _mean(weight, side)}
    return out


def _four(sums: dict[str, np.ndarray], crs: np.ndarray) -> np.ndarray:
    """Coarseness, contrast, directionality and line-likeness ``(4, H, W)`` from :func:`_texture_sums`."""
    m1, m2, m3, m4 = sums["m1"], sums["m2"], sums["m3"], sums["m4"]
    var = np.maximum(m2 - m1 * m1, 1e-12)
    mu4 = np.maximum(m4 - 4 * m1 * m3 + 6 * m1 * m1 * m2 - 3 * m1**4, var * var)
    con = np.sqrt(var) / (mu4 / (var * var)) ** 0.25
    inv = 1.0 / (sums["w"] + 1e-3)
    r2 = np.hypot(sums["c2"], sums["s2"]) * inv
    r4 = np.hypot(sums["c4"], sums["s4"]) * inv
    lin = sums["lin_cos"] / (sums["lin_w"] + 1e-3)
    return np.stack([crs, con, np.maximum(r2, r4), lin])


def _best_scale(g: np.ndarray, max_k: int) -> np.ndarray:
    """Tamura's ``S_best = 2^k`` of each pixel: the scale whose window means differ most across it."""
    best_e, best = np.full(g.shape, -1.0, np.float32), np.full(g.shape, 2.0, np.float32)
    for k in range(1, max_k + 1):
        h = 2 ** (k - 1)
        a = _mean(g, 2**k)
        e = np.maximum(np.abs(_shift(a, 0, h) - _shift(a, 0, -h)), np.abs(_shift(a, h, 0) - _shift(a, -h, 0)))
        better = e > best_e
        best_e[better], best[better] = e[better], 2.0**k
    return best


def reference_features(rgb: np.ndarray, cfg: Config) -> np.ndarray:
    """The ten raw features of ``uint8 (H, W, 3)`` RGB on the bundle's grid, ``(10, ceil(H/s), ceil(W/s))``
    float32, in the order of :data:`~litchi_torch.feature_maps.FEATURE_NAMES`."""
    fc = cfg.features
    s, win = fc.stride, fc.window
    f = rgb.astype(np.float32) / 255.0
    h, w = -(-rgb.shape[0] // s), -(-rgb.shape[1] // s)
    # The window of cell i covers px s*i + (s*2 - 1)/2 +- win/2, so it is sampled at s*i + s.
    ys, xs = np.minimum(np.arange(h) * s + s, rgb.shape[0] - 1), np.minimum(np.arange(w) * s + s, rgb.shape[1] - 1)
    at = np.ix_(ys, xs)
    lab = cv2.cvtColor(f, cv2.COLOR_RGB2Lab)
    ycrcb = cv2.cvtColor(f, cv2.COLOR_RGB2YCrCb)
    grey = f.mean(axis=2)
    colour = [f[..., 0] - f[..., 2], grey, ycrcb[..., 2], lab[..., 2]]
    colour = [_mean(c, fc.colour_window)[at] for c in colour]
    g = grey * 255.0
    best = _best_scale(g, fc.coarseness_max_k)
    whole = _four(_texture_sums(g, win, fc.edge_threshold, fc.line_distance), _mean(best, win))
    sub_side = win // fc.regularity_subwindows
    sub = _four(_texture_sums(g, sub_side, fc.edge_threshold, fc.line_distance), _mean(best, sub_side))
    ranges = np.array([2.0**fc.coarseness_max_k, *(REGULARITY_RANGES[k] for k in REGULARITY_RANGES)], np.float32)
    offsets = [(dy, dx) for dy in (-sub_side // 2, sub_side // 2) for dx in (-sub_side // 2, sub_side // 2)]
    subs = np.stack(
        [sub[:, np.clip(ys + dy, 0, g.shape[0] - 1)][:, :, np.clip(xs + dx, 0, g.shape[1] - 1)] for dy, dx in offsets]
    )
    regularity = 1.0 - REGULARITY_R * (subs.std(axis=0) / ranges[:, None, None]).sum(axis=0)
    texture = whole[(slice(None), *at)]
    return np.stack([*colour, *texture, regularity, texture[0] + texture[1]]).astype(np.float32)


def _sklearn_classifiers(state: dict[str, Any]) -> dict[str, Any]:
    """The bundle's four fitted classifiers as scikit-learn estimators holding the same parameters."""
    from sklearn.naive_bayes import GaussianNB
    from sklearn.neighbors import KNeighborsClassifier
    from sklearn.neural_network import MLPClassifier
    from sklearn.svm import LinearSVC

    members = {k: v["state"] for k, v in state["bank"]["members"].items()}
    cfg = {k: v["config"] for k, v in state["bank"]["members"].items()}
    classes = np.array([0, 1])
    nb = GaussianNB()
    nb.classes_, nb.theta_, nb.var_ = classes, members["bayes"]["mean"].numpy(), members["bayes"]["var"].numpy()
    nb.class_prior_ = np.exp(members["bayes"]["log_prior"].numpy())
    knn = KNeighborsClassifier(n_neighbors=int(cfg["knn"]["k"]), metric="cosine", algorithm="brute")
    knn.fit(members["knn"]["bank"].numpy(), members["knn"]["bank_labels"].numpy().astype(int))
    hidden = members["bp"]["hidden_layer.weight"].numpy()
    mlp = MLPClassifier(hidden_layer_sizes=(hidden.shape[0],), activation="logistic")
    mlp.partial_fit(np.zeros((2, hidden[0].size)), classes, classes=classes)
    mlp.coefs_ = [hidden.reshape(hidden.shape[0], -1).T, members["bp"]["output_layer.weight"].numpy().reshape(-1, 1)]
    mlp.intercepts_ = [members["bp"]["hidden_layer.bias"].numpy(), members["bp"]["output_layer.bias"].numpy()]
    svm = LinearSVC()
    svm.classes_, svm.coef_ = classes, members["svm"]["weight"].numpy()[None]
    svm.intercept_ = np.array([float(members["svm"]["bias"])])
    return {"bayes": nb, "knn": knn, "bp": mlp, "svm": svm}


class ReferencePipeline:
    """The reference for one bundle and calibration; :meth:`locate` times each stage (ms).

    Args:
        bundle: the bundle whose classifiers and standardisation it holds.
        calibration: the rig's calibration at the raw image size (it rectifies the raw views).
        working: the same at the working size (the views are reduced to it after rectification,
            as the runtime does; its focal length, baseline and Q match and triangulate).
        cfg: the bundle's configuration.
    """

    def __init__(self, bundle: str | Path, calibration: Any, working: Any, cfg: Config) -> None:
        import torch

        state = torch.load(Path(bundle) / "state.pt", map_location="cpu", weights_only=True)
        self.cfg = cfg
        self.mean = state["extractor"]["mean"].numpy()[:, None, None]
        self.std = state["extractor"]["std"].numpy()[:, None, None]
        self.classifiers = _sklearn_classifiers(state)
        self.working = working
        lx, ly, rx, ry = calibration.rectification_maps()
        self.maps = ((lx, ly), (rx, ry))
        self.size = (int(working.image_size[0]), int(working.image_size[1]))

    def labels(self, rgb: np.ndarray) -> dict[str, np.ndarray]:
        """Each classifier's fruit labels ``bool (h, w)`` on the feature grid of a working image."""
        return self.predict((reference_features(rgb, self.cfg) - self.mean) / self.std)

    def predict(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """Each classifier's fruit labels ``bool (h, w)`` from standardised features ``(10, h, w)``."""
        d, h, w = x.shape
        cells = x.reshape(d, -1).T
        padded = np.pad(x, ((0, 0), (1, 1), (1, 1)), mode="edge")
        hood = np.stack([padded[:, i : i + h, j : j + w] for i in range(3) for j in range(3)], axis=1)
        hood = hood.reshape(d * 9, -1).T  # (cells, D * 9) in the conv weight's (D, 3, 3) order
        out = {name: clf.predict(cells) for name, clf in self.classifiers.items() if name != "bp"}
        out["bp"] = self.classifiers["bp"].predict(hood)
        return {k: v.reshape(h, w).astype(bool) for k, v in out.items()}

    def _circles(self, fruit: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
        """``(N, 3)`` circles (x, y, r) px of the OR mask ``fruit`` on the grid, by ``cv2.HoughCircles``."""
        rc, fc = self.cfg.recognition, self.cfg.features
        mask = cv2.resize(
            fruit.astype(np.uint8) * 255,
            (fruit.shape[1] * fc.stride, fruit.shape[0] * fc.stride),
            interpolation=cv2.INTER_NEAREST,
        )[: shape[0], : shape[1]]
        r_min = rc.circles.radius_min_px / rc.circles.radius_widen
        r_max = rc.circles.radius_max_px * rc.circles.radius_widen
        n, blobs, stats, _ = cv2.connectedComponentsWithStats(mask)
        small = stats[:, cv2.CC_STAT_AREA] < rc.masks.min_blob_fraction * math.pi * r_min**2
        mask[small[blobs] & (blobs > 0)] = 0
        side = 2 * int(rc.masks.closing_radius_px) + 1
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (side, side)))
        votes = _HOUGH_SHARE * 2 * math.pi * r_min
        found = cv2.HoughCircles(
            cv2.GaussianBlur(mask, (5, 5), 1.0),
            cv2.HOUGH_GRADIENT,
            dp=1,
            minDist=rc.merge_distance_px,
            param1=100,
            param2=votes,
            minRadius=int(r_min),
            maxRadius=int(math.ceil(r_max)),
        )
        return np.zeros((0, 3)) if found is None else found[0]

    def _clusters(self, circles: np.ndarray) -> list[tuple[float, float, float, float]]:
        """Boxes of the paper's distance clusters of ``circles`` (single linkage: DBSCAN, one sample per core)."""
        from sklearn.cluster import DBSCAN

        if len(circles) == 0:
            return []
        ids = DBSCAN(eps=self.cfg.recognition.clusters.link_distance_px, min_samples=1).fit_predict(circles[:, :2])
        boxes = []
        for k in np.unique(ids):
            c = circles[ids == k]
            boxes.append(
                (
                    float((c[:, 0] - c[:, 2]).min()),
                    float((c[:, 1] - c[:, 2]).min()),
                    float((c[:, 0] + c[:, 2]).max()),
                    float((c[:, 1] + c[:, 2]).max()),
                )
            )
        return boxes

    def _match(self, left: np.ndarray, right: np.ndarray, boxes: list, focal: float, baseline: float) -> list:
        """Per box ``(disparity, ncc)`` or ``None``: ``cv2.matchTemplate`` along its rows."""
        sc = self.cfg.stereo.matching
        ml, mr = ((v[..., 0].astype(np.float32) - v[..., 1] + 255) / 510 for v in (left, right))
        if sc.blur_sigma_px > 0:
            ml, mr = (cv2.GaussianBlur(v, (0, 0), sc.blur_sigma_px) for v in (ml, mr))
        d_lo = int(focal * baseline / sc.max_depth_mm)
        d_hi = int(math.ceil(focal * baseline / sc.min_depth_mm))
        out = []
        for x1, y1, x2, y2 in boxes:
            c0, r0 = max(0, int(x1)), max(0, int(y1))
            c1, r1 = min(ml.shape[1] - 1, int(x2)), min(ml.shape[0] - 1, int(y2))
            tol = sc.row_tolerance_px
            lo, hi = max(0, c0 - d_hi), c0 - d_lo
            if hi <= lo or r0 - tol < 0 or r1 + tol >= mr.shape[0] or c1 - c0 < 3:
                out.append(None)
                continue
            band = mr[r0 - tol : r1 + tol + 1, lo : hi + c1 - c0 + 1]
            scores = cv2.matchTemplate(band, ml[r0 : r1 + 1, c0 : c1 + 1], cv2.TM_CCOEFF_NORMED)
            _, best, _, (bx, _) = cv2.minMaxLoc(scores)
            out.append((c0 - (lo + bx), best) if best >= sc.ncc_threshold else None)
        return out

    def locate(self, left: np.ndarray, right: np.ndarray) -> tuple[dict[str, float], dict[str, Any]]:
        """Time each stage on one raw pair at the working size: ``(timing_ms, outcome)``."""
        work = self.working
        t0 = time.perf_counter()
        rl, rr = (cv2.remap(v, mx, my, cv2.INTER_LINEAR) for v, (mx, my) in zip((left, right), self.maps))
        if rl.shape[1::-1] != self.size:
            rl, rr = (cv2.resize(v, self.size, interpolation=cv2.INTER_AREA) for v in (rl, rr))
        t1 = time.perf_counter()
        labels = self.labels(rl)
        t2 = time.perf_counter()
        fruit = np.logical_or.reduce(list(labels.values()))
        circles = self._circles(fruit, rl.shape[:2])
        boxes = self._clusters(circles)
        t3 = time.perf_counter()
        matches = self._match(rl, rr, boxes, work.focal_px, work.baseline_mm)
        points = [
            cv2.perspectiveTransform(np.array([[[(b[0] + b[2]) / 2, (b[1] + b[3]) / 2, m[0]]]], np.float64), work.Q)
            for b, m in zip(boxes, matches)
            if m is not None
        ]
        t4 = time.perf_counter()
        timing = {
            "rectify": t1 - t0,
            "features and classifiers": t2 - t1,
            "post-processing": t3 - t2,
            "match": t4 - t3,
            "total": t4 - t0,
        }
        outcome = {"labels": labels, "fruit": len(circles), "clusters": len(boxes), "matched": len(points)}
        return {k: v * 1e3 for k, v in timing.items()}, outcome
