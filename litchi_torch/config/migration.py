"""The configuration's older layouts: which key went where, and stored configurations upgraded.

The sections were split by reader (``recognition.masks / circles / candidates / judge /
clusters``, ``stereo.calibration / matching``, ``metrics``, the renderer's rig in ``synthetic``).
Bundles store their configuration, so :func:`upgrade_config_dict` moves theirs; a user's YAML or
``--set`` with an old key is refused with its new path (:mod:`litchi_torch.config.loading`).
"""

from __future__ import annotations

import copy
from typing import Any

from litchi_torch.errors import ConfigError

#: Key paths of the layout before the sub-sections -> their paths now (None: removed, read nowhere).
#: Bundles store their configuration, so :func:`upgrade_config_dict` maps theirs; a user's YAML
#: with an old key gets a :class:`ConfigError` naming the new one.
RENAMED_KEYS: dict[str, str | None] = {
    "recognition.dilation_radius_px": "recognition.masks.dilation_radius_px",
    "recognition.mask_morphology": "recognition.masks.morphology",
    "recognition.closing_radius_px": "recognition.masks.closing_radius_px",
    "recognition.min_blob_fraction": "recognition.masks.min_blob_fraction",
    "recognition.fill_holes": "recognition.masks.fill_holes",
    "recognition.hough_radius_min_px": "recognition.circles.radius_min_px",
    "recognition.hough_radius_max_px": "recognition.circles.radius_max_px",
    "recognition.radius_widen": "recognition.circles.radius_widen",
    "recognition.hough_sensitivity": "recognition.circles.hough_sensitivity",
    "recognition.min_new_fraction": "recognition.circles.min_new_fraction",
    "recognition.min_support": "recognition.circles.min_support",
    "recognition.min_fill": "recognition.circles.min_fill",
    "recognition.hough_candidates": "recognition.circles.hough_candidates",
    "recognition.image_radius_min_px": "recognition.candidates.radius_min_px",
    "recognition.image_radius_max_px": "recognition.candidates.radius_max_px",
    "recognition.image_blur_sigma_px": "recognition.candidates.blur_sigma_px",
    "recognition.image_canny_high": "recognition.candidates.canny_high",
    "recognition.image_circularity": "recognition.candidates.circularity",
    "recognition.image_min_fill": "recognition.candidates.min_fill",
    "recognition.image_nms": "recognition.candidates.nms",
    "recognition.image_mask_weight": "recognition.candidates.mask_weight",
    "recognition.image_fine_radius_max_px": "recognition.candidates.fine_radius_max_px",
    "recognition.image_fine_circularity": "recognition.candidates.fine_circularity",
    "recognition.image_fine_blur_sigma_px": "recognition.candidates.fine_blur_sigma_px",
    "recognition.image_blob_scales": "recognition.candidates.blob_scales",
    "recognition.image_blob_rim_share": "recognition.candidates.blob_rim_share",
    "recognition.image_blob_rim_drop": "recognition.candidates.blob_rim_drop",
    "recognition.candidate_scorer": "recognition.judge.enabled",
    "recognition.scored_merge": "recognition.judge.merge",
    "recognition.head_flips": "recognition.judge.flips",
    "recognition.head_scales": "recognition.judge.scales",
    "recognition.head_group": "recognition.judge.group",
    "recognition.small_fruit_pass": "recognition.judge.small_fruit_pass",
    "recognition.small_fruit_keep": "recognition.judge.small_fruit_keep",
    "recognition.small_fruit_min_score": "recognition.judge.small_fruit_min_score",
    "recognition.link_distance_px": "recognition.clusters.link_distance_px",
    "recognition.cluster_label_source": "recognition.clusters.label_source",
    "recognition.cluster_distance_px": "synthetic.cluster_distance_px",
    "recognition.missed_fraction": "metrics.missed_fraction",
    "recognition.iou_threshold": "metrics.iou_threshold",
    "stereo.baseline_mm": "synthetic.baseline_mm",
    "stereo.focal_length_mm": "synthetic.focal_length_mm",
    "stereo.pixel_size_um": "synthetic.pixel_size_um",
    "stereo.sensor_width": "synthetic.sensor_width",
    "stereo.sensor_height": "synthetic.sensor_height",
    "stereo.board_views": "synthetic.board_views",
    "stereo.board_pattern": "stereo.calibration.board_pattern",
    "stereo.square_mm": "stereo.calibration.square_mm",
    "stereo.min_calibration_views": "stereo.calibration.min_views",
    "stereo.rectify_alpha": "stereo.calibration.rectify_alpha",
    "stereo.ncc_threshold": "stereo.matching.ncc_threshold",
    "stereo.min_depth_mm": "stereo.matching.min_depth_mm",
    "stereo.max_depth_mm": "stereo.matching.max_depth_mm",
    "stereo.row_tolerance_px": "stereo.matching.row_tolerance_px",
    "stereo.subpixel": "stereo.matching.subpixel",
    "stereo.match_channel": "stereo.matching.channel",
    "stereo.match_blur_sigma_px": "stereo.matching.blur_sigma_px",
    "stereo.ordering_constraint": "stereo.matching.ordering_constraint",
    "stereo.size_prior": "stereo.matching.size_prior",
    "stereo.fruit_fallback": "stereo.matching.fruit_fallback",
    "stereo.max_mean_difference": "stereo.matching.max_mean_difference",
    "stereo.consistency_px": "stereo.matching.consistency_px",
    "stereo.fruit_diameter_range_mm": "stereo.matching.fruit_diameter_range_mm",
    "stereo.radius_tolerance": "stereo.matching.radius_tolerance",
    "features.directionality_bins": None,
}


def upgrade_config_dict(data: dict[str, Any] | None) -> dict[str, Any]:
    """A stored configuration (nested dicts, e.g. a bundle manifest's) in the current layout.

    Keys of the layout before the sub-sections move to their paths in :data:`RENAMED_KEYS`, removed
    ones are dropped, every other key stays as it is (so a current configuration passes unchanged).
    The result is validated by :func:`~litchi_torch.config.config_from_dict` as any other.

    Raises:
        ConfigError: a key is set at both its old and its new path.
    """
    out = copy.deepcopy(data) if isinstance(data, dict) else {}
    for old, new in RENAMED_KEYS.items():
        section, key = old.split(".")
        values = out.get(section)
        if not isinstance(values, dict) or key not in values:
            continue
        value = values.pop(key)
        if new is None:
            continue
        *parents, leaf = new.split(".")
        node = out
        for part in parents:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                break
        else:
            if leaf in node:
                raise ConfigError(f"'{old}' and '{new}' are both set; '{old}' is the older name of '{new}'")
            node[leaf] = value
    return out
