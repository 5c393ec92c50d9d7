"""Annotation readers: YOLO boxes, YOLO segmentation, Pascal VOC, COCO and the synthetic scenes.

Every reader returns :class:`Sample` objects, one per image, in the pixel convention of DESIGN.md
section 3 (x right, y down, boxes ``(x1, y1, x2, y2)``). What a format gives:

=================  ===============  ===================  ===============  =========
format             ``fruit_boxes``  ``fruit_polygons``   ``cluster_boxes``  condition
=================  ===============  ===================  ===============  =========
YOLO boxes         role "fruit"     ``None``             role "cluster"   ``None``
YOLO segmentation  from polygons    role "fruit"         role "cluster"   ``None``
Pascal VOC         role "fruit"     ``None``             role "cluster"   ``None``
COCO JSON          role "fruit"     if ``segmentation``  role "cluster"   ``None``
synthetic scene    from polygons    instances.png        truth.json       as given
=================  ===============  ===================  ===============  =========

An array with zero rows means "annotated, and there are none"; ``None`` means "this format or
this class mapping does not say". A class mapping names the role of every class: ``"fruit"``
(one box or outline per fruit), ``"cluster"`` (one box per bunch) or ``"ignore"``. A class that
the mapping does not name is an error, so that a wrong mapping cannot silently drop fruit.

A malformed file raises :class:`~litchi_torch.errors.DataError` naming the file and the line
(``labels/012.txt:3: expected 5 numbers (class cx cy w h), got 4``). With ``lenient=True`` the
reader warns (:class:`AnnotationWarning`) and skips that line, or the whole file when the file
itself is unusable.

One module per format (:mod:`.yolo`, :mod:`.voc`, :mod:`.coco`, :mod:`.synthetic_scenes`); the
record and the shared rules in :mod:`.sample`, box / polygon / mask conversions in
:mod:`.geometry`, image lookup and size in :mod:`.images`. This package re-exports them all.
"""

from __future__ import annotations

from litchi_torch.data.annotations.coco import read_coco
from litchi_torch.data.annotations.geometry import boxes_to_mask, polygon_to_box, polygons_to_boxes, polygons_to_mask
from litchi_torch.data.annotations.images import IMAGE_SUFFIXES, find_image, image_size
from litchi_torch.data.annotations.sample import AnnotationWarning, Role, Sample, sample_folders, samples_digest
from litchi_torch.data.annotations.synthetic_scenes import read_synthetic
from litchi_torch.data.annotations.voc import read_voc, read_voc_dir
from litchi_torch.data.annotations.yolo import read_yolo, read_yolo_dir, read_yolo_seg

__all__ = [
    "Role",
    "Sample",
    "AnnotationWarning",
    "sample_folders",
    "samples_digest",
    "IMAGE_SUFFIXES",
    "image_size",
    "find_image",
    "read_yolo",
    "read_yolo_seg",
    "read_yolo_dir",
    "read_voc",
    "read_voc_dir",
    "read_coco",
    "read_synthetic",
    "polygon_to_box",
    "polygons_to_boxes",
    "polygons_to_mask",
    "boxes_to_mask",
]
