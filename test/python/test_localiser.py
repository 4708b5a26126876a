"""Person localiser: letterbox and heatmap geometry, targets, peak decoding, flip augmentation,
export, and a tiny render-train-export run."""
import json
import os

import numpy as np
import pytest
import torch

from transfusion_pose import localiser as loc
from transfusion_pose import localiser_train as lt


def test_letterbox_keeps_the_aspect_at_the_top_left():
    frame = np.full((1002, 1000, 3), 200, np.uint8)
    canvas, scale = loc.letterbox(frame)
    assert canvas.shape == (loc.INPUT_SIZE, loc.INPUT_SIZE, 3)
    assert scale == pytest.approx(loc.INPUT_SIZE / 1002)
    cols = np.nonzero(canvas.any(axis=(0, 2)))[0]
    assert cols[-1] + 1 == round(1000 * scale) == loc.INPUT_SIZE  # 1000 of 1002 rounds to full
    wide, s2 = loc.letterbox(np.full((480, 640, 3), 9, np.uint8))
    assert s2 == pytest.approx(0.25) and wide[120:].max() == 0 and wide[:120].min() == 9


def test_cell_and_pixel_are_inverse_and_cell_centres_sit_mid_stride():
    uv = np.array([[123.4, 567.8], [0.0, 0.0]])
    assert np.allclose(loc.cell_to_pixel(loc.pixel_to_cell(uv, 0.16), 0.16), uv)
    assert np.allclose(loc.cell_to_pixel([0, 0], 1.0), [(loc.STRIDE - 1) / 2] * 2)


@pytest.mark.parametrize("uv, cells", [((500.0, 480.0), 0.2), ((37.5, 911.0), 0.2),
                                       ((998.0, 3.0), 0.75)])  # no sub-cell fit on the border
def test_target_decodes_back_to_the_root(uv, cells):
    scale = loc.INPUT_SIZE / 1000
    target = loc.root_target(uv, scale, True)
    assert target.shape == (loc.INPUT_SIZE // loc.STRIDE,) * 2 and target.max() <= 1.0
    peaks = loc.decode_peaks(target, scale, threshold=0.3)
    assert len(peaks) == 1
    cell_px = loc.STRIDE / scale
    assert np.hypot(peaks[0][0] - uv[0], peaks[0][1] - uv[1]) < cells * cell_px
    assert not loc.root_target(uv, scale, False).any()


def test_flip_moves_the_target_with_the_image():
    rng = np.random.default_rng(0)
    canvas, scale = loc.letterbox(np.zeros((480, 640, 3), np.uint8))
    canvas[:120, :, 1] = 50  # the image part
    uv = np.array([[100.0, 200.0]])
    while True:  # draw until the flip is taken
        c, t = lt.augment(canvas[None], uv, np.array([scale]), np.array([True]), rng)
        peak = loc.decode_peaks(t[0], scale)[0]
        if abs(peak[0] - 100.0) > 50:
            break
    w = 160  # canvas columns of the image part
    assert peak[0] == pytest.approx((w - 1 - 100.0 * scale) / scale, abs=0.2 * loc.STRIDE / scale)
    assert peak[1] == pytest.approx(200.0, abs=0.2 * loc.STRIDE / scale)
    assert c.shape == (1,) + canvas.shape and c.dtype == np.uint8


def test_focal_loss_prefers_the_right_peak():
    target = torch.from_numpy(loc.root_target((80.0, 80.0), 1.0, True))[None, None]
    good = torch.where(target > 0.5, torch.tensor(4.0), torch.tensor(-6.0))
    bad = torch.roll(good, shifts=10, dims=-1)
    assert loc.focal_loss(good, target) < loc.focal_loss(bad, target)


def test_export_loads_with_metadata(tmp_path):
    model = loc.LocaliserNet(8)
    path = str(tmp_path / "l.pt")
    meta = loc.export_localiser(model, path, {"note": "test"})
    extra = {"metadata.json": ""}
    module = torch.jit.load(path, _extra_files=extra)
    assert json.loads(extra["metadata.json"]) == meta and meta["kind"] == "person_localiser"
    out = module(torch.zeros(2, 3, loc.INPUT_SIZE, loc.INPUT_SIZE))
    assert out.shape == (2, 1, loc.INPUT_SIZE // loc.STRIDE, loc.INPUT_SIZE // loc.STRIDE)
    assert float(out.min()) >= 0 and float(out.max()) <= 1


def test_tiny_render_train_export(tmp_path):
    out = str(tmp_path / "run")
    assert lt.main(["--out", out, "--samples", "2", "--val-samples", "1", "--steps", "2",
                    "--val-every", "1", "--batch-size", "2", "--width", "8", "--threads", "1"]) == 0
    assert os.path.isfile(os.path.join(out, "localiser.pt"))
    rows = open(os.path.join(out, "train.csv")).read().strip().splitlines()
    assert rows[0].startswith("step,") and len(rows) == 3
    c, s, r, v = lt.render_sample(0, 0)
    assert c.dtype == np.uint8 and c.shape[1:] == (loc.INPUT_SIZE, loc.INPUT_SIZE, 3)
    assert len(s) == len(r) == len(v) == len(c) >= 2
    again = lt.render_sample(0, 0)[0]
    assert np.array_equal(c, again)  # a pure function of (seed, index)


def test_focal_loss_has_a_positive_when_the_root_is_between_cells():
    # The root between four cells: no target value reaches 1, the peak cell is still positive.
    target = torch.from_numpy(loc.root_target((83.5, 83.5), 1.0, True))[None, None]  # cell 20.5
    assert float(target.max()) < 0.9
    flat = torch.full_like(target, -9.0)  # "nobody here" everywhere
    assert float(loc.focal_loss(flat, target)) > 1.0  # missing the person costs
    empty = torch.zeros_like(target)
    assert float(loc.focal_loss(flat, empty)) < 0.01
