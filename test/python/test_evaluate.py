"""evaluate.py's benchmark splits: the test worlds stay those of the card, the selection worlds
are new, and no two benchmarks or splits share a world."""
import json
import pytest

from transfusion_pose.evaluate import (BENCHMARKS, DEFAULT_BENCHMARKS, MAX_PARTS, SPLITS,
                                       benchmark_worlds, split_parts)
from transfusion_pose.train_data import BENCHMARK_SEED_BASE


def test_the_test_split_keeps_the_reported_worlds():
    assert benchmark_worlds("synth_unseen", "test", 2) == [
        ("synth_unseen", BENCHMARK_SEED_BASE, None), ("synth_unseen", BENCHMARK_SEED_BASE + 1, None)]
    assert benchmark_worlds("h36m_s9", "test", 1) == [("h36m_s9", BENCHMARK_SEED_BASE + 1000, None)]
    assert benchmark_worlds("synth_seen", "test", 2) == [
        ("synth_seen", BENCHMARK_SEED_BASE + 2000, 0), ("synth_seen", BENCHMARK_SEED_BASE + 2001, 1)]
    assert benchmark_worlds("gestures_h36m", "test", 1) == [
        ("gestures_h36m", BENCHMARK_SEED_BASE + 3000, None)]
    # the checkpoint rule's mean stays over the three benchmarks of the card; gestures is opt-in
    assert DEFAULT_BENCHMARKS == ("h36m_s9", "synth_seen", "synth_unseen")
    assert BENCHMARKS["gestures_h36m"]["gestures"] == 1.0


def test_no_two_benchmarks_or_splits_share_a_world():
    seeds, rigs, folders = [], [], set()
    for name in BENCHMARKS:
        for split in SPLITS:
            worlds = benchmark_worlds(name, split, MAX_PARTS)
            assert len(worlds) == MAX_PARTS
            folders.add(worlds[0][0])
            seeds += [seed for _, seed, _ in worlds]
            rigs += [rig for _, _, rig in worlds if rig is not None]
    assert len(seeds) == len(set(seeds)) == len(BENCHMARKS) * len(SPLITS) * MAX_PARTS
    assert len(rigs) == len(set(rigs)) == len(SPLITS) * MAX_PARTS  # synth_seen's training rigs
    assert folders == {n + s["suffix"] for n in BENCHMARKS for s in SPLITS.values()}


@pytest.mark.parametrize("args, match", [(("nope", "test", 1), "--benchmarks"),
                                         (("h36m_s9", "train", 1), "--split"),
                                         (("h36m_s9", "test", 0), "--parts"),
                                         (("h36m_s9", "test", MAX_PARTS + 1), "--parts")])
def test_bad_arguments_name_the_option(args, match):
    with pytest.raises(ValueError, match=match):
        benchmark_worlds(*args)


def test_each_split_has_its_default_number_of_worlds():
    assert split_parts("test") == 4  # the card's test numbers are on these 4 worlds
    # Choosing between checkpoints needs more worlds than reporting one (MODEL_CARD.md, session 13).
    assert split_parts("selection") == 12
    assert split_parts("selection", 3) == 3  # an explicit --parts wins
    with pytest.raises(ValueError, match="--split"):
        split_parts("train")


def test_bone_check_defaults_to_the_triangulations_and_the_official_decoding_turns_it_off():
    from transfusion_pose import checkpoint_selection as cs
    from transfusion_pose import evaluate
    default = evaluate._parameters().field_default("include/transfusion_pose/triangulation.h",
                                                   "TriangulationOptions", "max_bone_ratio")
    assert default > 0
    args = evaluate.build_parser().parse_args(["--models", "m.pt"])
    assert args.max_bone_ratio is None and evaluate.max_bone_ratio(args) == default
    official = evaluate.build_parser().parse_args(["--models", "m.pt"] + cs.DECODINGS["official"])
    assert evaluate.max_bone_ratio(official) == 0.0
    assert not official.subpixel and not official.left_right_check


def record_pipeline_runs(monkeypatch, evaluate):
    """Replace evaluate.run_pipeline by a stand-in that writes an empty pose file -> the list of
    each run's extra offline_pipeline arguments."""
    calls = []

    def fake_run(pipeline, part, model, out_json, crop, threads, precision="fp32", extra_args=()):
        calls.append(list(extra_args))
        with open(out_json, "w") as f:
            f.write("{}")
        return {"frames": 1}, 0.5

    monkeypatch.setattr(evaluate, "run_pipeline", fake_run)
    return calls


def test_flip_test_is_off_by_default_and_a_flip_run_never_reuses_a_plain_one(tmp_path, monkeypatch):
    from transfusion_pose import evaluate
    calls = record_pipeline_runs(monkeypatch, evaluate)
    model = tmp_path / "m.pt"
    model.write_bytes(b"x")
    out_json = str(tmp_path / "part0.json")
    plain = evaluate.build_parser().parse_args(["--models", str(model), "--reuse"])
    flip = evaluate.build_parser().parse_args(["--models", str(model), "--reuse", "--flip-test"])
    assert not plain.flip_test and flip.flip_test
    evaluate.run_or_reuse("pipeline", str(tmp_path), str(model), out_json, plain)
    evaluate.run_or_reuse("pipeline", str(tmp_path), str(model), out_json, plain)  # reused
    evaluate.run_or_reuse("pipeline", str(tmp_path), str(model), out_json, flip)
    evaluate.run_or_reuse("pipeline", str(tmp_path), str(model), out_json, flip)  # reused
    assert len(calls) == 2
    assert "--flip-test" not in calls[0] and calls[1][-1] == "--flip-test"


def test_a_pose_file_of_another_triangulation_is_never_reused(tmp_path, monkeypatch):
    """A record from before the triangulation key (the DLT of session 36 and earlier) is run
    again; the new record is then reused."""
    from transfusion_pose import evaluate
    calls = record_pipeline_runs(monkeypatch, evaluate)
    model = tmp_path / "m.pt"
    model.write_bytes(b"x")
    out_json = str(tmp_path / "part0.json")
    args = evaluate.build_parser().parse_args(["--models", str(model), "--reuse"])
    evaluate.run_or_reuse("pipeline", str(tmp_path), str(model), out_json, args)
    with open(out_json + ".run") as f:
        record = json.load(f)
    assert record["key"]["triangulation"] == evaluate.TRIANGULATION
    del record["key"]["triangulation"]
    with open(out_json + ".run", "w") as f:
        json.dump(record, f)
    evaluate.run_or_reuse("pipeline", str(tmp_path), str(model), out_json, args)  # run again
    evaluate.run_or_reuse("pipeline", str(tmp_path), str(model), out_json, args)  # reused
    assert len(calls) == 2


def test_peak_smoothing_defaults_to_the_pair_fusions_and_a_run_with_another_never_reuses(
        tmp_path, monkeypatch):
    from transfusion_pose import checkpoint_selection as cs
    from transfusion_pose import evaluate
    default = evaluate._parameters().field_default("include/transfusion_pose/pipeline.h",
                                                   "PairFusionOptions", "subpixel_blur")
    assert default > 0
    args = evaluate.build_parser().parse_args(["--models", "m.pt"])
    assert args.subpixel_blur is None and evaluate.subpixel_blur(args) == default
    assert cs.decoding_blur("defaults") == default and cs.decoding_blur("official") == 0.0
    calls = record_pipeline_runs(monkeypatch, evaluate)
    model = tmp_path / "m.pt"
    model.write_bytes(b"x")
    out_json = str(tmp_path / "part0.json")
    for blur in (None, None, "0", "0", "2.0"):  # the default, again (reused), raw, again, another
        argv = ["--models", str(model), "--reuse"] + (["--subpixel-blur", blur] if blur else [])
        evaluate.run_or_reuse("pipeline", str(tmp_path), str(model), out_json,
                              evaluate.build_parser().parse_args(argv))
    assert [c[c.index("--subpixel-blur") + 1] for c in calls] == [repr(float(default)), "0.0", "2.0"]
