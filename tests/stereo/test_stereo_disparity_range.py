"""The disparity band searched (section 2.5): from the depth range, d = f B / Z."""

from __future__ import annotations

import numpy as np
import pytest

from litchi_torch.errors import InputError
from litchi_torch.stereo.disparity_range import disparity_range_from_depth


def test_disparity_range_from_depth() -> None:
    # The paper's rig at 640x480: f = 6 mm / 3.75 um / 2 = 800 px, B = 200 mm.
    assert disparity_range_from_depth(800.0, 200.0, 300.0, 2000.0) == (80, 534)
    lo, hi = disparity_range_from_depth(1234.5, 120.0, 450.0, 1700.0)
    assert lo == int(np.floor(1234.5 * 120 / 1700)) and hi == int(np.ceil(1234.5 * 120 / 450))
    with pytest.raises(InputError):
        disparity_range_from_depth(800.0, 200.0, 2000.0, 300.0)
