"""The NCC matcher on Middlebury 2003 pairs: 41 px templates against the ground-truth disparity."""

from __future__ import annotations

import pytest

from litchi_torch.stereo.middlebury import load_middlebury, middlebury_template_check


@pytest.mark.realdata
@pytest.mark.parametrize("scene", ["cones", "teddy"])
def test_middlebury_41px_templates(shared_set, scene) -> None:
    left, right, gt = load_middlebury(shared_set("stereo", f"middlebury2003_{scene}"))
    assert left.shape == (375, 450, 3) and gt.max() <= 55.0
    res = middlebury_template_check(left, right, gt)
    print(
        f"\nmiddlebury {scene}: {res['within_1px']}/{res['points']} = {res['within_1px_share']:.1%} of 41x41 "
        f"templates within 1 px of the GT (median |error| {res['median_abs_error_px']:.2f} px); "
        f"{res['consistent']} pass the left-right check, {res['consistent_within_1px_share']:.1%} of them within 1 px"
    )
    # 41x41 windows straddle depth edges and slanted surfaces in these scenes; see the report.
    assert res["within_1px_share"] >= 0.5 and res["median_abs_error_px"] < 1.0
    # The left-right check drops few templates, and mostly wrong ones.
    assert res["consistent"] >= 0.85 * res["points"]
    assert res["consistent_within_1px_share"] > res["within_1px_share"]
    assert res["within_1px"] - res["consistent_within_1px"] < 0.5 * (res["points"] - res["consistent"])
    assert middlebury_template_check(left, right, gt) == res  # deterministic
