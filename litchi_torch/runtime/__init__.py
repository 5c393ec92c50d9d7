"""The torch-free runtime: recognition with an exported bundle and the whole stereo pipeline.

The public API: :class:`Recognizer` (fruit and A / B / C clusters of one image),
:class:`StereoLocator` (clusters of a stereo pair with their 3-D positions in mm) and
:func:`load_calibration` (a stereo rig's YAML).
"""

from litchi_torch.runtime.pipeline import StereoLocation, StereoLocator, load_calibration
from litchi_torch.runtime.recognizer import Recognition, Recognizer

__all__ = ["Recognition", "Recognizer", "StereoLocation", "StereoLocator", "load_calibration"]
