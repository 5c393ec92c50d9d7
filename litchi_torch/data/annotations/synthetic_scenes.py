"""The synthetic scenes rendered by :mod:`litchi_torch.data.synthetic`, read as samples.

The folder format belongs to the renderer's package; this turns each scene's instance image into
fruit outlines and its truth into cluster boxes and a condition code, so that rendered sets train
and evaluate like the real ones.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from litchi_torch.data.annotations.geometry import _boxes, polygons_to_boxes
from litchi_torch.data.annotations.sample import Sample


def read_synthetic(path: str | Path) -> list[Sample]:
    """Read synthetic scenes rendered by :mod:`litchi_torch.data.synthetic`.

    The folder format belongs to that package (``litchi_torch.data.synthetic.dataset.FORMAT``);
    its ``read_dataset`` lists the scenes and its ``read_scene`` reads and checks each one. Per
    scene: ``image_path`` is ``left.png``; each fruit with visible pixels in ``instances.png``
    gives the outline of its largest visible part (``fruit_polygons``, with their bounding boxes
    as ``fruit_boxes``; fruit seen on fewer than three outline vertices are left out);
    ``cluster_boxes`` are the clusters' ``box_left``; ``condition`` is the scene's condition
    code (SFP, SFN, SBP, SBN, CP, CN).

    Args:
        path: a dataset folder (``DIR`` with ``scenes/NNNN/``) or one scene folder.

    Raises:
        DataError: not a synthetic dataset or scene, or a malformed scene file.
    """
    # Imported here: the renderer is a large package that the other readers do not need.
    from litchi_torch.data.synthetic import dataset as synthetic

    path = Path(path)
    folders = [path] if (path / "truth.json").is_file() else synthetic.read_dataset(path)
    return [_synthetic_sample(folder, synthetic.read_scene(folder)) for folder in folders]


def _synthetic_sample(folder: Path, scene: Any) -> Sample:
    truth = scene.truth
    polygons = []
    for fruit in truth["fruit"]:
        visible = (scene.instances == fruit["id"]).astype(np.uint8)
        contours, _ = cv2.findContours(visible, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        if contours:
            outline = max(contours, key=cv2.contourArea).reshape(-1, 2).astype(np.float64)
            if len(outline) >= 3:
                polygons.append(outline)
    clusters = [c["box_left"] for c in truth["clusters"] if c.get("box_left") is not None]
    return Sample(
        image_path=folder / "left.png",
        fruit_boxes=polygons_to_boxes(polygons),
        fruit_polygons=tuple(polygons),
        cluster_boxes=_boxes(clusters),
        condition=truth.get("condition"),
        source=str(folder / "truth.json"),
        image_size=(int(truth["image_size"][0]), int(truth["image_size"][1])),
    )
