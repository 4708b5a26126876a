"""Checkpoint selection: the card's rule (a candidate ships only when its selection mean is at
least the margin under the shipped model's), the ledger, and a watch that scores each export of a
run once (the evaluation itself is evaluate.py's, tested elsewhere; here a stand-in returns
results in its format)."""
import json
import math
import os
import shutil

import numpy as np
import pytest
import torch

from transfusion_pose import checkpoint_selection as cs
from transfusion_pose.evaluate import model_image_size
from transfusion_pose.export import export_torchscript, read_metadata
from transfusion_pose.model import TransFusion, TransFusionConfig, randomize_weights
from transfusion_pose.skeleton import JOINTS

CFG = TransFusionConfig(image_size=64)


def results_for(label, mpjpe):
    """evaluate.py's results.json content for one label: {kind: MPJPE mm}."""
    return {"results": {b: {label: {"mpjpe_mm": m, "mpjpe_hidden_joints_mm": m + 30.0,
                                    "jdr": 0.45, "lr_collapse": 0.006}}
                        for b, m in mpjpe.items()}}


def ledger_row(label, mean, split="selection", decoding="defaults", md5=None):
    return {"label": label, "mean": mean, "split": split, "decoding": decoding,
            "md5": md5 or label, "kind": "export", "step": 0}


def test_the_rule_needs_the_margin():
    shipped = ledger_row("shipped", 64.24)
    near = ledger_row("s16_17000", 63.5)
    best, ref, ships = cs.verdict([shipped, near], "shipped")
    assert best["label"] == "s16_17000" and ref["label"] == "shipped" and not ships  # noise
    far = ledger_row("s16_18000", 63.2)
    test_only = ledger_row("s16_19000", 50.0, split="test")  # the test split never chooses
    official = ledger_row("s16_19500", 50.0, decoding="official")
    best, _, ships = cs.verdict([shipped, near, far, test_only, official], "shipped")
    assert best["label"] == "s16_18000" and ships
    assert cs.verdict([shipped, far], "shipped", margin=2.0)[2] is False
    assert cs.verdict([near], None)[2] is True  # nothing shipped to beat
    best, ref, ships = cs.verdict([shipped], "shipped")
    assert best is None and ref["label"] == "shipped" and not ships


def test_the_rule_with_the_postures_needs_the_margin_and_no_loss_elsewhere():
    """Sessions 25 on: the mean over the three kinds and gestures_h36m's selection split, at least
    the margin lower, and no benchmark more than the margin worse."""
    g = "gestures_h36m"

    def row(label, kinds, postures):
        r = {**ledger_row(label, 0.0), "subpixel_blur": 1.0,
             **cs.row_from_results(results_for(label, dict(zip(cs.KINDS, kinds))), label)}
        extra = {"md5": label, "subpixel_blur": 1.0, "benchmark": g, "split": "selection",
                 "decoding": "defaults", "mpjpe": postures}
        return r, extra
    shipped, e_shipped = row("shipped", (44.0, 39.3, 39.3), 61.0)
    better, e_better = row("s25_1000", (43.8, 38.0, 39.0), 50.0)  # better everywhere
    trade, e_trade = row("s25_1500", (45.5, 37.0, 37.0), 40.0)  # h36m_s9 1.5 mm worse
    unscored, _ = row("s25_2000", (30.0, 30.0, 30.0), 0.0)  # no posture score: not a candidate
    rows, extras = [shipped, better, trade, unscored], [e_shipped, e_better, e_trade]
    stale = {**e_better, "split": "test", "mpjpe": 10.0}  # a test-split row never counts
    best, ref, ships = cs.verdict(rows, "shipped", blur=1.0, extras=extras + [stale],
                                  rule_extras=(g,))
    assert best["label"] == "s25_1000" and ships  # s25_1500 has the lower mean, but a loss
    assert best["rule_mean"] == pytest.approx((43.8 + 38.0 + 39.0 + 50.0) / 4)
    assert ref["rule_mean"] == pytest.approx((44.0 + 39.3 + 39.3 + 61.0) / 4)
    best, _, ships = cs.verdict([shipped, trade], "shipped", blur=1.0,
                                extras=[e_shipped, e_trade], rule_extras=(g,))
    assert best["label"] == "s25_1500" and not ships
    # The three kinds alone (sessions 12-24): s25_1000's mean is only 0.6 mm lower, and the trade
    # ships, its 1.5 mm loss on h36m_s9 unchecked.
    best, _, ships = cs.verdict([shipped, better, trade], "shipped", blur=1.0, extras=extras)
    assert best["label"] == "s25_1500" and ships
    assert not cs.verdict([shipped, better], "shipped", blur=1.0, extras=extras)[2]
    table = cs.card_row(cs.rule_rows([better], extras, 1.0, (g,))[0], rule_extras=(g,))
    assert table.endswith("| 40.3 | 50.0 | 42.7 |")
    assert cs.card_row(cs.rule_rows([unscored], extras, 1.0, (g,))[0],
                       rule_extras=(g,)).endswith("| 30.0 | - | - |")


def run_with_one_export(tmp_path):
    """-> (run folder with the export of step 500, empty exports folder, a shipped export)."""
    run, exports = tmp_path / "run", tmp_path / "exports"
    run.mkdir()
    exports.mkdir()
    shipped = tmp_path / "shipped.pt"
    export(shipped, 16000, seed=9)
    export(run / "model_latest.pt", 500)
    return run, exports, shipped


def postures_results(label, mpjpe, per_joint):
    """evaluate.py's results.json content for one label on gestures_h36m."""
    return {"results": {"gestures_h36m": {label: {
        "mpjpe_mm": mpjpe, "mpjpe_hidden_joints_mm": 80.0, "jdr": 0.5, "lr_collapse": 0.002,
        "gross_joints": 0.061, "mpjpe_per_joint_mm": per_joint}}}}


def test_watch_scores_the_rule_extras_on_their_selection_split(tmp_path, capsys):
    run, exports, shipped = run_with_one_export(tmp_path)
    calls = []

    def fake_evaluate(model, label, split, decoding, out, args, benchmarks=None):
        calls.append((label, split, tuple(benchmarks or ())))
        if not benchmarks:  # the three kinds: the candidate 0.5 mm better
            return results_for(label, {b: 40.0 if label == "t_500" else 40.5 for b in cs.KINDS})
        return postures_results(label, 50.0 if label == "t_500" else 60.0, [40.0] * len(JOINTS))

    args = cs.build_parser().parse_args(
        ["--exports", str(exports), "--shipped", str(shipped), "--eval-dir", str(tmp_path / "eval"),
         "watch", "--run", str(run), "--tag", "t", "--poll", "0", "--test-every", "0"])
    assert args.rule_extras == ["gestures_h36m"]  # the default
    cs.watch(args, fake_evaluate, polls=1)
    assert calls == [("shipped", "selection", ()), ("shipped", "selection", ("gestures_h36m",)),
                     ("t_500", "selection", ()), ("t_500", "selection", ("gestures_h36m",))]
    out = capsys.readouterr().out
    assert "gestures_h36m, selection split, defaults, in the rule" in out
    assert "| t_500 | **40.0" in out and "| **40.0** | **50.0** | **42.5** |" in out
    assert "best candidate t_500 42.50 mm against the shipped shipped 45.38 mm: ship it" in out
    assert (exports / "selection.png").stat().st_size > 0


def test_ledger_row_and_card_row():
    row = cs.row_from_results(results_for("m", {"h36m_s9": 68.02, "synth_seen": 60.2,
                                                "synth_unseen": 64.44}), "m")
    assert row["mean"] == pytest.approx((68.02 + 60.2 + 64.44) / 3, abs=1e-3)
    assert row["h36m_s9_jdr"] == pytest.approx(45.0) and row["synth_seen_collapse"] == pytest.approx(0.6)
    row["label"] = "16000"
    assert cs.card_row(row) == ("| 16000 | 68.0 / 98.0 / 45.0 / 0.6 | 60.2 / 90.2 / 45.0 / 0.6 | "
                                "64.4 / 94.4 / 45.0 / 0.6 | 64.2 |")
    assert cs.card_row(row, bold=True).startswith("| 16000 | **68.0 / 98.0")


def test_kind_and_step_of_exports_and_averages():
    assert cs.model_kind_and_step({"provenance": {"step": 16000}}) == ("export", 16000)
    avg = {"provenance": {"step": 12500, "weight_average_of": [{"step": 9000}, {"step": 12500}]}}
    assert cs.model_kind_and_step(avg) == ("average", 12500)
    assert cs.model_kind_and_step(None) == ("export", None)


def export(path, step, seed=1):
    export_torchscript(randomize_weights(TransFusion(CFG), seed).eval(), CFG, str(path),
                       gpe_frame="pair", provenance={"step": step})


def test_watch_scores_each_export_once(tmp_path, capsys):
    run, exports = tmp_path / "run", tmp_path / "exports"
    run.mkdir()
    shipped = tmp_path / "shipped.pt"
    export(shipped, 16000, seed=9)
    calls = []

    def fake_evaluate(model, label, split, decoding, out, args):
        calls.append((label, split, decoding))
        # the shipped model at 64.2 mm, step 500 at 63.6 (not enough), step 1000 at 62.0
        m = {"shipped": 64.2, "t_500": 63.6, "t_1000": 62.0}[label]
        return results_for(label, {b: m for b in cs.KINDS})

    def args_for(*extra):
        return cs.build_parser().parse_args(
            ["--exports", str(exports), "--shipped", str(shipped), "--eval-dir", str(tmp_path / "eval"),
             "--rule-extras", "none", "watch", "--run", str(run), "--tag", "t", "--poll", "0",
             *extra])
    os.makedirs(exports)
    export(run / "model_latest.pt", 500)
    assert cs.watch(args_for(), fake_evaluate, polls=1) == 0
    assert calls == [("shipped", "selection", "defaults"), ("t_500", "selection", "defaults")]
    assert (exports / "t_500.pt").is_file()
    assert "keep the shipped model" in capsys.readouterr().out

    cs.watch(args_for(), fake_evaluate, polls=2)  # a restarted watch: nothing scored twice
    assert len(calls) == 2
    export(run / "model_latest.pt", 517, seed=2)  # a stop's export: not at a multiple of --every
    cs.watch(args_for(), fake_evaluate, polls=1)
    assert len(calls) == 2 and not (exports / "t_517.pt").exists()

    export(run / "model_latest.pt", 1000, seed=3)  # selection, then the test split twice
    cs.watch(args_for(), fake_evaluate, polls=1)
    assert calls[2:] == [("t_1000", "selection", "defaults"), ("t_1000", "test", "defaults"),
                         ("t_1000", "test", "official")]
    out = capsys.readouterr().out
    assert "best candidate t_1000 62.00 mm against the shipped shipped 64.20 mm: ship it" in out
    assert "| t_1000 | **62.0" in out
    rows = cs.read_ledger(str(exports))
    assert [(r["label"], r["step"], r["split"]) for r in rows] == [
        ("shipped", 16000, "selection"), ("t_500", 500, "selection"), ("t_1000", 1000, "selection"),
        ("t_1000", 1000, "test"), ("t_1000", 1000, "test")]
    assert (exports / "selection.png").stat().st_size > 0

    # A copy of a scored file under another name is known by its content.
    shutil.copyfile(exports / "t_500.pt", tmp_path / "again.pt")
    args = cs.build_parser().parse_args(["--exports", str(exports), "--rule-extras", "none",
                                         "score", "--models", str(tmp_path / "again.pt")])
    assert cs.score(str(tmp_path / "again.pt"), "again", "selection", "defaults", args,
                    fake_evaluate)["label"] == "t_500"
    assert len(calls) == 5


def test_watch_exports_a_missed_step_again_from_its_checkpoint(tmp_path, capsys):
    run, exports = tmp_path / "run", tmp_path / "exports"
    (run / "checkpoints").mkdir(parents=True)
    exports.mkdir()
    (run / "val.csv").write_text("step,time_s,val_pck\n500,1.0,0.5\n1000,2.0,0.75\n")
    model = randomize_weights(TransFusion(CFG), 4)
    args_of_run = {"variant": "fusion_gpe_pair", "gpe_frame": "pair", "dataset": "synth"}
    ema = randomize_weights(TransFusion(CFG), 5).state_dict()
    torch.save({"step": 1000, "model": model.state_dict(), "ema": ema, "config": CFG.to_dict(),
                "args": args_of_run}, run / "checkpoints" / "step_0001000.pt")
    export(run / "model_latest.pt", 500)
    calls = []

    def fake_evaluate(model, label, split, decoding, out, args):
        calls.append(label)
        if label == "t_500":  # while step 500 is scored, the run passes steps 1000 and 1500
            export(run / "model_latest.pt", 1517, seed=2)  # and stops: 1000's export is gone
        return results_for(label, {b: 60.0 for b in cs.KINDS})

    args = cs.build_parser().parse_args(
        ["--exports", str(exports), "--shipped", str(tmp_path / "none.pt"), "--eval-dir",
         str(tmp_path / "eval"), "--rule-extras", "none", "watch", "--test-every", "0", "--run",
         str(run), "--tag", "t", "--poll", "0"])
    cs.watch(args, fake_evaluate, polls=3)
    assert calls == ["t_500", "t_1000"]  # 1500 has no checkpoint left: named, not scored
    out = capsys.readouterr().out
    assert "export of step 1000 was overwritten before it was copied; exported again" in out
    assert "export of step 1500 was overwritten" in out and "step_0001500.pt" in out
    meta = read_metadata(str(exports / "t_1000.pt"))
    assert meta["provenance"]["step"] == 1000 and meta["provenance"]["val_pck"] == 0.75
    # the EMA weights, as the run exports them
    again = torch.jit.load(str(exports / "t_1000.pt")).state_dict()
    assert torch.allclose(again["model.conv1.weight"], ema["conv1.weight"])
    assert not torch.allclose(again["model.conv1.weight"], model.state_dict()["conv1.weight"])


def test_a_restarted_watch_takes_the_runs_kept_exports_after_its_newest_row(tmp_path, capsys):
    run, exports = tmp_path / "run", tmp_path / "exports"
    (run / "exports").mkdir(parents=True)
    exports.mkdir()
    calls = []

    def fake_evaluate(model, label, split, decoding, out, args):
        calls.append(label)
        return results_for(label, {b: 60.0 for b in cs.KINDS})

    args = cs.build_parser().parse_args(
        ["--exports", str(exports), "--shipped", str(tmp_path / "none.pt"), "--eval-dir",
         str(tmp_path / "eval"), "--rule-extras", "none", "watch", "--test-every", "0", "--run",
         str(run), "--tag", "t", "--poll", "0"])
    export(run / "exports" / "step_0000500.pt", 500)
    shutil.copyfile(run / "exports" / "step_0000500.pt", run / "model_latest.pt")
    cs.watch(args, fake_evaluate, polls=1)
    assert calls == ["t_500"]
    # The watch is stopped; the run goes on to step 2000 (no checkpoints of 1000 / 1500 left).
    for step in (1000, 1500, 2000):
        export(run / "exports" / f"step_{step:07d}.pt", step, seed=step)
    shutil.copyfile(run / "exports" / "step_0002000.pt", run / "model_latest.pt")
    cs.watch(args, fake_evaluate, polls=1)  # a new watch: nothing lost, nothing twice
    assert calls == ["t_500", "t_1000", "t_1500", "t_2000"]
    for step in (1000, 1500, 2000):
        assert read_metadata(str(exports / f"t_{step}.pt"))["provenance"]["step"] == step
    assert "overwritten" not in capsys.readouterr().out


def test_a_partial_archive_is_not_an_export(tmp_path):
    path = tmp_path / "m.pt"
    export(path, 500)
    assert read_metadata(str(path))["provenance"]["step"] == 500
    data = path.read_bytes()
    (tmp_path / "half.pt").write_bytes(data[: len(data) // 2])  # a file still being written
    assert read_metadata(str(tmp_path / "half.pt")) is None
    assert read_metadata(str(tmp_path / "missing.pt")) is None
    # evaluate.py reads the input size from the metadata alone, and names a file that has none.
    assert model_image_size(str(path))[0] == CFG.image_size
    with pytest.raises(ValueError, match="half.pt is not an archive"):
        model_image_size(str(tmp_path / "half.pt"))


def test_bad_arguments_name_the_option(tmp_path):
    (tmp_path / "notes.txt").write_text("not a model")
    with pytest.raises(ValueError, match="--models"):
        cs.main(["--exports", str(tmp_path / "e"), "score", "--models", str(tmp_path / "notes.txt")])
    with pytest.raises(ValueError, match="--run"):
        cs.main(["--exports", str(tmp_path / "e"), "watch", "--run", str(tmp_path / "nope"),
                 "--tag", "t"])
    with pytest.raises(ValueError, match="--margin"):
        cs.main(["--exports", str(tmp_path / "e"), "--margin", "-1", "report"])
    with pytest.raises(ValueError, match="--stage"):
        cs.main(["--exports", str(tmp_path / "e"), "curve-rows", "--name", "n", "--stage", "s",
                 "--pairs-k", "0"])


def test_curve_rows_come_from_the_official_test_scores(tmp_path, capsys):
    exports = tmp_path / "exports"
    exports.mkdir()
    for label, step, split, decoding, mpjpe in (("s23_1000", 1000, "test", "official", 60.44),
                                                ("s23_1000", 1000, "test", "defaults", 50.0),
                                                ("s23_500", 500, "selection", "defaults", 45.0),
                                                ("s23_2000", 2000, "test", "official", 58.96),
                                                ("x_3000", 3000, "test", "official", 70.0)):
        row = {**ledger_row(label, 0.0, split, decoding), "step": step,
               **cs.row_from_results(results_for(label, {b: mpjpe for b in cs.KINDS}), label)}
        cs.append_ledger(str(exports), row)
    run = tmp_path / "run"
    run.mkdir()
    (run / "val.csv").write_text("step,time_s,val_pck\n1000,1.0,0.9204\n1500,2.0,0.93\n")
    argv = ["--exports", str(exports), "curve-rows", "--run", str(run),
            "--name", "fusion restart 4", "--stage", "long 30000 restart +{step}", "--pairs-k", "548", "--tag", "s23"]
    assert cs.main(argv) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines == ["fusion restart 4,long 30000 restart +1000,556,60.4,60.4,60.4,0.6,0.6,0.6,"
                     "45.0,45.0,45.0,0.920",
                     "fusion restart 4,long 30000 restart +2000,564,59.0,59.0,59.0,0.6,0.6,0.6,"
                     "45.0,45.0,45.0,"]  # no validation at step 2000: an empty cell
    curve = tmp_path / "curve.csv"
    curve.write_text("# a comment\n" + ",".join(cs.CURVE_FIELDS) + "\n" + lines[0] + "\n")
    assert cs.main(argv + ["--append", str(curve)]) == 0
    assert "1 rows added" in capsys.readouterr().out
    assert curve.read_text().splitlines()[2:] == lines  # the row it had is not added twice
    cs.main(argv + ["--append", str(curve)])
    assert curve.read_text().splitlines()[2:] == lines
    (tmp_path / "other.csv").write_text("run,stage\n")
    with pytest.raises(ValueError, match="other.csv: expected the header"):
        cs.main(argv + ["--append", str(tmp_path / "other.csv")])


def test_fusion_gain_reads_the_test_rows_of_each_decoding(tmp_path, capsys):
    exports = tmp_path / "exports"
    exports.mkdir()
    for label, split, decoding, mpjpe in (("fusion", "test", "official", 60.0),
                                          ("fusion", "test", "defaults", 45.0),
                                          ("fusion", "selection", "defaults", 1.0),
                                          ("single", "test", "official", 80.0),
                                          ("single", "test", "defaults", 50.0),
                                          ("other", "test", "official", 75.0)):
        row = {**ledger_row(label, 0.0, split, decoding), "scored_utc": "2026-12-24T00:00:00Z",
               "subpixel_blur": cs.decoding_blur(decoding),
               **cs.row_from_results(results_for(label, {b: mpjpe for b in cs.KINDS}), label)}
        cs.append_ledger(str(exports), row)
    for label, occluded in (("fusion", 70.0), ("single", 100.0)):  # official only
        out = tmp_path / "eval" / f"test_official_{label}"
        out.mkdir(parents=True)
        (out / "results.json").write_text(json.dumps(
            {"results": {b: {label: {"mpjpe_occluded_mm": occluded}} for b in cs.KINDS}}))
    entries = cs.fusion_gain(cs.read_ledger(str(exports)), "fusion", ["single", "other"],
                             str(tmp_path / "eval"))
    assert [(e["decoding"], e["single"]) for e in entries] == [
        ("defaults", "single"), ("official", "single"), ("official", "other")]
    a, c, g = entries[1]["h36m_s9_mpjpe"]
    assert (a, c) == (60.0, 80.0) and g == pytest.approx(-25.0)
    assert entries[1]["synth_seen_hidden"][2] == pytest.approx(100 * (90 - 110) / 110)
    assert entries[0]["synth_unseen_mpjpe"][2] == pytest.approx(-10.0)
    assert entries[1]["h36m_s9_occluded"] == (70.0, 100.0, pytest.approx(-30.0))
    assert all(math.isnan(x) for x in entries[0]["h36m_s9_occluded"])  # no results.json
    assert cs.main(["--exports", str(exports), "--eval-dir", str(tmp_path / "eval"), "gain",
                    "--fusion", "fusion", "--single", "single"]) == 0
    out = capsys.readouterr().out
    assert ("| official | single | 60.0 / 80.0 / -25.0 % | 70.0 / 100.0 / -30.0 % | "
            "90.0 / 110.0 / -18.2 %") in out and "| defaults | single |" in out
    assert cs.main(["--exports", str(exports), "--eval-dir", str(tmp_path / "eval"), "gain",
                    "--fusion", "fusion", "--single", "single", "--decodings", "defaults"]) == 0
    out = capsys.readouterr().out
    assert "| defaults | single |" in out and "| official |" not in out
    with pytest.raises(ValueError, match="no test-split rows of fusion"):
        cs.main(["--exports", str(exports), "gain", "--fusion", "fusion", "--single", "nope"])


def world_results(label, worlds):
    """evaluate.py's results.json content with per-world means: worlds {kind: [MPJPE mm]}, 25
    frames a world, the occluded frames 10 mm and the hidden joints 40 mm above."""
    def world(m):
        return {"mpjpe_mm": m, "scored_frames": 25, "mpjpe_occluded_mm": m + 10.0,
                "scored_occluded_frames": 20, "mpjpe_hidden_joints_mm": m + 40.0,
                "hidden_joints": 30}
    return {"frames_per_part": 25,
            "results": {b: {label: {"worlds": [world(m) for m in ms]}} for b, ms in worlds.items()}}


def test_the_change_over_worlds_pools_them_and_resamples_them_together():
    def sums(means, counts):
        return np.array(means, float) * counts, np.array(counts, float)
    # 20 % lower on every world: no interval, whatever the worlds
    point, lo, hi = cs.paired_change(sums([40, 80, 64], [25] * 3), sums([50, 100, 80], [25] * 3))
    assert (point, lo, hi) == pytest.approx((-20.0, -20.0, -20.0))
    # pooled by counts, not by worlds: (10 * 1 + 30 * 3) / 4 = 25 against 50
    point = cs.paired_change(sums([10, 30], [1, 3]), sums([50, 50], [1, 3]))[0]
    assert point == pytest.approx(-50.0)
    # a gain on one world only: the interval spans from none to the gain of that world
    point, lo, hi = cs.paired_change(sums([50, 50, 50, 25], [25] * 4), sums([50] * 4, [25] * 4))
    assert point == pytest.approx(-12.5) and -50.0 <= lo < point < hi == pytest.approx(0.0)
    with pytest.raises(ValueError, match="3 and 2 worlds"):
        cs.paired_change(sums([1, 2, 3], [1] * 3), sums([1, 2], [1] * 2))


def test_gain_on_more_worlds_evaluates_the_ledgers_files_and_compares_with_the_mean(tmp_path,
                                                                                     capsys):
    exports = tmp_path / "exports"
    exports.mkdir()
    for label in ("fusion", "sv_a", "sv_b"):
        (exports / f"{label}.pt").write_bytes(b"model")
        cs.append_ledger(str(exports), {**ledger_row(label, 0.0, "test"), "model": str(
            exports / f"{label}.pt"), "scored_utc": "2026-12-24T00:00:00Z"})
    worlds = {"fusion": [40.0, 40.0], "sv_a": [50.0, 50.0], "sv_b": [50.0, 30.0]}
    calls = []

    def evaluate(model, label, split, decoding, out, args, parts=None):
        calls.append((os.path.basename(model), split, decoding, os.path.basename(out), parts))
        return world_results(label, {b: worlds[label] for b in cs.KINDS})
    args = cs.build_parser().parse_args(["--exports", str(exports), "--eval-dir", str(tmp_path),
                                         "gain", "--fusion", "fusion", "--single", "sv_a", "sv_b",
                                         "--parts", "2", "--resamples", "200"])
    assert cs.gain_on_worlds(args, evaluate) == 0
    assert calls[:3] == [("fusion.pt", "test", "defaults", "test2_defaults_fusion", 2),
                         ("sv_a.pt", "test", "defaults", "test2_defaults_sv_a", 2),
                         ("sv_b.pt", "test", "defaults", "test2_defaults_sv_b", 2)]
    assert len(calls) == 6 and calls[3][2] == "official"
    args.decodings = ["official"]
    calls.clear()
    assert cs.gain_on_worlds(args, evaluate) == 0
    assert [c[2] for c in calls] == ["official"] * 3
    out = capsys.readouterr().out
    assert "test split of 2 worlds x 25 frames" in out
    assert "| defaults | sv_a | 40.0 / 50.0 / -20.0 % [-20.0, -20.0] | 50.0 / 60.0 / -16.7 %" in out
    # the mean of the two per world (50, 40): 45 mm, -11.1 %
    assert "| official | mean of 2 | 40.0 / 45.0 / -11.1 % [" in out
    entries = cs.fusion_gain_worlds({"defaults": ("fusion", world_results("fusion", {
        b: worlds["fusion"] for b in cs.KINDS}))}, {"defaults": [("sv_b", world_results("sv_b", {
            b: worlds["sv_b"] for b in cs.KINDS}))]})
    assert [e["single"] for e in entries] == ["sv_b"]  # no mean of one
    assert entries[0]["synth_unseen_hidden"][:3] == (80.0, 80.0, pytest.approx(0.0))
    # files instead of labels (a clean clone has no ledger): labelled by their names
    (tmp_path / "shipped.pt").write_bytes(b"model")
    worlds["shipped"] = worlds["fusion"]
    args.fusion, args.single = str(tmp_path / "shipped.pt"), ["sv_a"]
    calls.clear()
    assert cs.gain_on_worlds(args, evaluate) == 0
    assert calls[0] == ("shipped.pt", "test", "official", "test2_official_shipped", 2)
    assert "| official | sv_a | 40.0 / 50.0 / -20.0 %" in capsys.readouterr().out
    with pytest.raises(ValueError, match="nope is not in the ledger"):
        cs.main(["--exports", str(exports), "gain", "--fusion", "fusion", "--single", "nope",
                 "--parts", "2"])
    with pytest.raises(ValueError, match="--parts/--resamples"):
        cs.main(["--exports", str(exports), "gain", "--fusion", "fusion", "--single", "sv_a",
                 "--parts", "1"])


def test_extra_benchmarks_are_recorded_beside_the_rule(tmp_path, capsys):
    run, exports, shipped = run_with_one_export(tmp_path)
    calls = []
    wrist = {j: i for i, j in enumerate(JOINTS) if j in cs.WRISTS}

    def fake_evaluate(model, label, split, decoding, out, args, benchmarks=None):
        calls.append((label, split, tuple(benchmarks or ())))
        if not benchmarks:  # the rule's three: the candidate no better than the shipped model
            return results_for(label, {b: 50.0 for b in cs.KINDS})
        per_joint = [40.0] * len(JOINTS)
        per_joint[wrist["lwri"]], per_joint[wrist["rwri"]] = 130.4, 141.6
        return postures_results(label, 52.3 if label == "t_500" else 63.6, per_joint)

    args = cs.build_parser().parse_args(
        ["--exports", str(exports), "--shipped", str(shipped), "--eval-dir", str(tmp_path / "eval"),
         "--rule-extras", "none", "watch", "--run", str(run), "--tag", "t", "--poll", "0",
         "--test-every", "0", "--extra-benchmarks", "gestures_h36m"])
    cs.watch(args, fake_evaluate, polls=1)
    assert calls == [("shipped", "selection", ()), ("shipped", "test", ("gestures_h36m",)),
                     ("t_500", "selection", ()), ("t_500", "test", ("gestures_h36m",))]
    extras = cs.read_extras(str(exports))
    assert [(r["label"], r["step"], r["benchmark"]) for r in extras] == [
        ("shipped", 16000, "gestures_h36m"), ("t_500", 500, "gestures_h36m")]
    assert float(extras[1]["rwri_mpjpe"]) == pytest.approx(141.6)
    assert float(extras[1]["gross"]) == pytest.approx(6.1)
    out = capsys.readouterr().out
    assert "| t_500 | 52.3 / 80.0 / 50.0 / 0.2 | 6.1 | 130 / 142 |" in out
    assert "keep the shipped model" in out  # the extras never enter the rule
    assert len(cs.read_ledger(str(exports))) == 2
    cs.watch(args, fake_evaluate, polls=1)  # a restarted watch scores nothing twice
    assert len(calls) == 4
    with pytest.raises(SystemExit):  # a rule benchmark is not an extra one
        cs.build_parser().parse_args(["score", "--models", "m.pt", "--extra-benchmarks",
                                       "h36m_s9"])
    with pytest.raises(SystemExit):
        cs.build_parser().parse_args(["--rule-extras", "gestures_h36m,h36m_s9", "report"])


def scoring_of_the_shipped(tmp_path, exports, shipped):
    """-> (report args with --shipped, the labels evaluated, an evaluate that scores 41.0 mm)."""
    calls = []

    def fake_evaluate(model, label, split, decoding, out, args, benchmarks=None):
        calls.append(label)
        return results_for(label, {b: 41.0 for b in cs.KINDS})

    args = cs.build_parser().parse_args(["--exports", str(exports), "--shipped", str(shipped),
                                         "--eval-dir", str(tmp_path / "eval"), "--rule-extras",
                                         "none", "report"])
    return args, calls, fake_evaluate


def test_rows_of_other_decoding_defaults_are_scored_again_and_never_compared(tmp_path, monkeypatch,
                                                                             capsys):
    """A ledger from before the subpixel_blur column (its rows: no smoothing) is rewritten with
    it; after the default changes, the shipped file is scored again and the rule compares only
    rows scored with the defaults in force."""
    exports = tmp_path / "exports"
    exports.mkdir()
    shipped = tmp_path / "shipped.pt"
    export(shipped, 16000, seed=9)
    old_fields = [f for f in cs.FIELDS if f != "subpixel_blur"]
    old = {**ledger_row("shipped", 0.0, md5=cs.md5_of(str(shipped))),
           **cs.row_from_results(results_for("shipped", {b: 42.0 for b in cs.KINDS}), "shipped"),
           "triangulation": cs.TRIANGULATION}
    stale = {**ledger_row("t_500", 0.0), **cs.row_from_results(
        results_for("t_500", {b: 30.0 for b in cs.KINDS}), "t_500"),
        "triangulation": cs.TRIANGULATION}  # far better, other defaults
    with open(exports / cs.LEDGER, "w") as f:
        f.write(",".join(old_fields) + "\n")
        for r in (old, stale):
            f.write(",".join(str(r.get(k, "")) for k in old_fields) + "\n")
    assert [r["subpixel_blur"] for r in cs.read_ledger(str(exports))] == [0.0, 0.0]
    monkeypatch.setattr(cs, "decoding_blur", lambda decoding: 1.0 if decoding == "defaults" else 0.0)
    args, calls, fake_evaluate = scoring_of_the_shipped(tmp_path, exports, shipped)
    row = cs.score(str(shipped), "shipped", "selection", "defaults", args, fake_evaluate)
    assert calls == ["shipped"] and row["subpixel_blur"] == 1.0
    rows = cs.read_ledger(str(exports))
    assert [(r["label"], r["subpixel_blur"]) for r in rows] == [
        ("shipped", 0.0), ("t_500", 0.0), ("shipped", 1.0)]
    with open(exports / cs.LEDGER) as f:
        assert f.readline().strip() == ",".join(cs.FIELDS)  # rewritten with the new column
    cs.score(str(shipped), "shipped", "selection", "defaults", args, fake_evaluate)
    assert calls == ["shipped"]  # scored once with these defaults
    cs.report(args)
    out = capsys.readouterr().out
    assert "no candidate scored yet" in out and "| t_500 |" not in out  # 30.0 was other defaults


def test_rows_of_another_triangulation_are_never_compared(tmp_path):
    """Rows from before the triangulation column (the DLT with px rejection) are left out of the
    rule, so the shipped file is scored again with the triangulation in force; the watch still
    knows which steps it scored."""
    exports = tmp_path / "exports"
    exports.mkdir()
    shipped = tmp_path / "shipped.pt"
    export(shipped, 16000, seed=9)
    old_fields = [f for f in cs.FIELDS if f != "triangulation"]
    old = {**ledger_row("shipped", 1.0, md5=cs.md5_of(str(shipped))),
           **cs.row_from_results(results_for("shipped", {b: 42.0 for b in cs.KINDS}), "shipped")}
    with open(exports / cs.LEDGER, "w") as f:
        f.write(",".join(old_fields) + "\n")
        f.write(",".join(str(old.get(k, "")) for k in old_fields) + "\n")
    assert cs.read_ledger(str(exports)) == []
    assert [r["triangulation"] for r in cs.read_ledger(str(exports), every_triangulation=True)] == [
        "dlt"]
    args, calls, fake_evaluate = scoring_of_the_shipped(tmp_path, exports, shipped)
    row = cs.score(str(shipped), "shipped", "selection", "defaults", args, fake_evaluate)
    assert calls == ["shipped"] and row["triangulation"] == cs.TRIANGULATION
    assert [r["triangulation"] for r in cs.read_ledger(str(exports), every_triangulation=True)] == [
        "dlt", cs.TRIANGULATION]
    cs.score(str(shipped), "shipped", "selection", "defaults", args, fake_evaluate)
    assert calls == ["shipped"]
