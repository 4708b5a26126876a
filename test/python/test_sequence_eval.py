"""Sequence metrics: present segments, lock-on delay after a cold start and a re-entry, missed
frames, skeletons while nobody is there, and the paired MPJPE comparison."""
import numpy as np
import pytest

from transfusion_pose import sequence_eval as se
from transfusion_pose.skeleton import JOINTS


def frame(i, root, dx=0.0):
    joints = [[root[0] + dx + 0.01 * j, root[1], root[2]] for j in range(len(JOINTS))]
    return {"id": f"{i:06d}", "joints_3d": joints}


def test_segments_split_at_absent_frames():
    ids = [f"{i:06d}" for i in range(7)]
    assert se.segments(ids, {"000002", "000003"}) == [ids[:2], ids[4:]]
    assert se.segments(ids, set()) == [ids]


def test_lock_delays_missed_frames_and_ghosts():
    ids = [f"{i:06d}" for i in range(10)]
    absent = {"000004", "000005"}
    gt = {"frames": [frame(i, (0, 0, 1)) for i in range(10) if f"{i:06d}" not in absent]}
    pred_frames = [frame(0, (3, 0, 1)),                     # cold start: wrong person place
                   frame(1, (0, 0, 1), dx=0.02),           # locked after 1 frame, 20 mm off
                   frame(2, (0, 0, 1)), frame(3, (0, 0, 1)),
                   frame(5, (7, 7, 1)),                     # a skeleton while nobody is there
                   frame(8, (0, 0, 1))]                     # re-entry: locked at 8
    pred = {"frames": pred_frames}
    m = se.sequence_metrics(pred, gt, ids, absent)
    assert m["lock_delays"] == [1, 2]
    assert m["missed_frames"] == 3 and m["present_frames"] == 8  # 6, 7 and 9
    assert m["skeletons_while_absent"] == 1
    assert m["errors_mm"]["000001"] == pytest.approx(20.0)
    assert m["errors_mm"]["000000"] == pytest.approx(3000.0)


def test_compare_uses_the_frames_both_runs_triangulated():
    ref = {"errors_mm": {"a": 10.0, "b": 30.0}}
    live = {"errors_mm": {"b": 45.0, "c": 1.0}}
    c = se.compare(ref, live)
    assert c["common_frames"] == 1 and c["ratio"] == pytest.approx(1.5)
    assert np.isnan(se.compare(ref, {"errors_mm": {}})["ratio"])


def test_a_folder_without_ground_truth_is_named(tmp_path):
    with pytest.raises(SystemExit, match="--dataset .* is not a sequence folder"):
        se.main(["--dataset", str(tmp_path / "nothing"), "--out", str(tmp_path / "out")])


def test_sequence_rate_from_the_stamps():
    gt = {"frames": [{"stamp": 1000.0 + 0.1 * k} for k in range(5)]}
    assert se.sequence_rate(gt) == pytest.approx(10.0)
    assert se.sequence_rate({"frames": [{"id": "000000"}]}) == pytest.approx(10.0)
    assert se.sequence_rate({"frames": [{"stamp": 0.0}, {"stamp": 0.2}]}, default=5) == \
        pytest.approx(5.0)
