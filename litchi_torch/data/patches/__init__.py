"""Training patches: 40x40 fruit and non-fruit crops, balanced and seeded (paper section 2.4.2).

The paper trained its classifiers on 150 mature-fruit samples and background samples, each
"processed into 40x40 pixels". :func:`build_patches` does the same from annotated images:

- **Fruit patches** come from one fruit each. Per-fruit boxes and polygons give the fruit's box.
  With ``training.fruit_window: box`` (the paper's), the crop is the square of side ``max(w, h)``
  (pixels) around the box centre (moved inside the image when it would cross the border), resized
  to the patch size, so every fruit fills its patch. With ``median`` or ``expected``, it is the
  image's fruit-scale window (below) centred on the box centre (edge pixels repeated beyond the
  border), so a fruit smaller than that looks small in its patch, as it does to the fixed 40 px
  window at inference. Sets with **cluster boxes only** have no per-fruit box: inside a cluster
  box, the fruit is taken to be the square window of side ``CLUSTER_FRUIT_FRACTION * min(w, h)``
  with the largest share of red pixels (``R - B >= RED_MIN_R_MINUS_B`` and ``R >= G``), kept only
  when that share is at least ``CLUSTER_MIN_RED_SHARE``: at most one patch per cluster. This selects
  fruit by colour, so such patches are biased towards red, well-lit fruit. **Fruit-only** images
  (studio close-ups with one fruit) give the bounding box of the largest region that differs from
  the border's median colour.
- The **fruit-scale window** of an image: the median side of its fruit squares (``box`` and
  ``median``), or the configured fruit diameter scaled to the image width (``expected``, and any
  image without fruit) -- for images at the working size, exactly the window inference uses.
- **Non-fruit patches** (leaves, branches, sky, background) are fruit-scale windows, resized to the
  patch size. A window is kept when at most ``training.background_max_overlap`` of its pixels lie
  on annotated fruit (polygons, else fruit boxes) or cluster boxes. Unlabelled fruit can still fall
  into them. A share ``training.near_miss_share`` of each image's non-fruit patches (drawn
  binomially, seeded) are instead **near-miss** windows: centred on a pixel off every annotated
  fruit at a distance to the nearest fruit pixel within ``training.near_miss_distance_px``, with
  any overlap -- the half-on-a-fruit windows a fruit's mask bleeds into (images without per-fruit
  annotation give none).

**Hard negatives** (ours, ``training.hard_negatives``): :func:`hard_negative_patches` adds, after
a first fit, the non-fruit windows that the classifiers call fruit most confidently (same window
scale and overlap rule as the other non-fruit patches); :func:`~litchi_torch.training.classifiers.train_model`
then fits again with them.

Counts come from ``training.fruit_patches`` and ``training.background_patches``; they are spread
over the images round-robin in a seeded random order, so that one image cannot dominate. When
fewer fruit (or background) patches can be made than asked for, the other class is trimmed so
that the configured ratio still holds, and a warning says so. The same samples, configuration
and seed always give the same patches.

The parts: :mod:`.sampling` (:func:`build_patches` and the per-image work), :mod:`.hard_negatives`,
:mod:`.fruit_windows` (where the fruit are, window scale, what non-fruit windows avoid),
:mod:`.crops` (square crops) and :mod:`.patch_set` (the labelled set and its files). This package
re-exports their public names.
"""

from __future__ import annotations

from litchi_torch.data.patches.crops import centred_square, context_crops, crop_patch, square_crop_box
from litchi_torch.data.patches.fruit_windows import CLUSTER_FRUIT_FRACTION, CLUSTER_MIN_RED_SHARE, RED_MIN_R_MINUS_B
from litchi_torch.data.patches.hard_negatives import hard_negative_patches
from litchi_torch.data.patches.patch_set import PatchSet, PatchSource
from litchi_torch.data.patches.sampling import PatchWarning, build_patches

__all__ = [
    "PatchSource",
    "PatchSet",
    "PatchWarning",
    "build_patches",
    "hard_negative_patches",
    "square_crop_box",
    "centred_square",
    "crop_patch",
    "context_crops",
    "CLUSTER_FRUIT_FRACTION",
    "CLUSTER_MIN_RED_SHARE",
    "RED_MIN_R_MINUS_B",
]
