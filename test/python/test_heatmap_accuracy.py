"""The 2-D heatmap accuracy of scripts/evaluate_heatmaps.py: on heatmaps that are the training
targets themselves, the sub-cell decoder follows the true offset (slope 1) when the Gaussians sit
at the joints and not at all (slope 0) when they sit at the rounded cells, the official
targets."""
import numpy as np
import pytest

from transfusion_pose import heatmap_accuracy as ha
from transfusion_pose.skeleton import UNION_JOINTS, UNION_TO_H36M
from transfusion_pose.targets import heatmap_targets

SIZE = 128


def views(unbiased, n=6, seed=4):
    rng = np.random.default_rng(seed)
    joints = rng.uniform(12, SIZE - 12, (n, 2, len(UNION_JOINTS), 2))
    joints[0, 1, UNION_TO_H36M[3]] = (-5.0, 40.0)  # outside the crop: not counted
    hm = np.stack([np.stack([heatmap_targets(joints[i, v], SIZE, unbiased=unbiased)[0]
                             for v in range(2)]) for i in range(n)])
    return hm, joints


def test_unbiased_maps_are_decoded_exactly_and_official_ones_only_to_the_cell():
    hm, joints = views(unbiased=True)
    r = ha.accuracy(hm, joints, SIZE, subpixel_blur=1.0)
    assert r["joints"] == 6 * 2 * 17 - 1  # the one outside dropped
    assert r["subcell_slope_x"] == pytest.approx(1.0, abs=0.02)
    assert r["subcell_slope_y"] == pytest.approx(1.0, abs=0.02)
    assert r["error_px_mean"] < 0.1 < r["argmax_error_px_mean"]
    # The cell argmax is at most half a cell (2 px) off per axis.
    assert r["argmax_error_px_median"] <= np.hypot(2.0, 2.0)

    hm, joints = views(unbiased=False)
    r = ha.accuracy(hm, joints, SIZE, subpixel_blur=1.0)
    assert abs(r["subcell_slope_x"]) < 0.02 and abs(r["subcell_slope_y"]) < 0.02
    assert r["error_px_mean"] == pytest.approx(r["argmax_error_px_mean"], abs=0.05)
