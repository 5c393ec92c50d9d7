"""Synthetic stereo litchi scenes and calibration boards with exact ground truth.

There is no public stereo litchi dataset, so this package renders one: the paper's rig (section 2.1:
two parallel 1280x960 cameras, 3.75 um pixels, 6 mm lenses, 200 mm apart), litchi bunches of one,
two and several fruit among leaves and branches under the six conditions of the paper's Table 1
(SFP SFN SBP SBN CP CN), and chessboard calibration pairs. Both views are ray-cast from one 3-D scene,
so occlusion, texture and disparity agree between them, and the truth is exact: fruit and cluster
positions in mm, projected circles and boxes, visible fractions, categories by the paper's 40 px
rule (section 2.3), per-pixel masks, instance ids and disparity.

Python::

    from litchi_torch.data.synthetic import render_scene, write_dataset, read_scene
    s = render_scene(seed=0, condition="SFP", size=(640, 480))   # s.left, s.right, s.truth, ...
    summary = write_dataset("out", n_scenes=12, seed=0, boards=True)
    s2 = read_scene("out/scenes/0000")

Command line: ``litchi synth --out DIR --scenes N --seed S [--condition CODE] [--size 640x480|1280x960]
[--boards]``.

Folder format (``SCHEMA_VERSION`` 1)::

    DIR/calibration_true.yaml    K1 D1 K2 D2 R T image_size (+ baseline_mm, focal_px)
    DIR/scenes/NNNN/             left.png right.png mask.png instances.png instances_right.png
                                 disparity.npy (float32 px, left view, 0 = sky) truth.json
    DIR/boards/                  left_00.png..left_14.png right_00.png..right_14.png,
                                 calibration_true.yaml, boards.yaml (pattern, square_mm, poses)

The full description of every field is :data:`FORMAT` (in :mod:`.dataset`).

``example_pair.png`` is ``render_scene(seed=21, condition="SFP")`` at 640x480, left and right side by
side, area-downsized to 576x216: a picture of what the renderer makes.
"""

from __future__ import annotations

from litchi_torch.data.synthetic.boards import board_object_points, render_boards, write_boards
from litchi_torch.data.synthetic.colour_stats import colour_stats, format_stats_table, voc_colour_stats
from litchi_torch.data.synthetic.dataset import (
    FORMAT,
    SCHEMA_VERSION,
    SyntheticScene,
    read_dataset,
    read_scene,
    render_scene,
    write_dataset,
)
from litchi_torch.data.synthetic.rig import StereoRig, make_rig
from litchi_torch.data.synthetic.scene import CONDITIONS, Scene, cluster_fruit
from litchi_torch.data.synthetic.scene_sampling import sample_scene

__all__ = [
    "CONDITIONS",
    "FORMAT",
    "SCHEMA_VERSION",
    "Scene",
    "StereoRig",
    "SyntheticScene",
    "board_object_points",
    "cluster_fruit",
    "colour_stats",
    "format_stats_table",
    "make_rig",
    "read_dataset",
    "read_scene",
    "render_boards",
    "render_scene",
    "sample_scene",
    "voc_colour_stats",
    "write_boards",
    "write_dataset",
]
