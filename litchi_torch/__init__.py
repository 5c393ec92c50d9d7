"""litchi_torch: recognition and stereo matching of clustered litchi fruit.

The package imports without torch: the torch-only stages live in sub-packages that import torch
themselves, and the ONNX runtime path (:mod:`litchi_torch.runtime`) needs only numpy, OpenCV and
onnxruntime.
"""

from __future__ import annotations

__version__ = "0.1.0"
