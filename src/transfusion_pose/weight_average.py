"""Weight averaging of exported models of one run (checkpoint averaging, as in SWA).

The long run's exports are EMA weights, yet its checkpoint-to-checkpoint noise on the benchmarks
is several mm (models/MODEL_CARD.md). Averaging the weights of exports a few hundred steps apart
on one trajectory (one warm-start chain, so one basin) averages that noise out at no training
cost. BatchNorm running statistics are averaged like the weights; they are not re-estimated.
"""
import argparse
import os

import torch

from transfusion_pose.export import export_torchscript, load_eager_from_export

# What must agree for an average to be a model of the same kind as its members.
_SAME_METADATA = ("config", "gpe_frame", "union_to_h36m", "graph")


def average_exports(paths, out_path, weights=None):
    """Write the weight average of the exported models `paths` to `out_path`; -> its metadata.

    Floating-point tensors (parameters and BatchNorm statistics) are averaged with `weights`
    (default equal); integer buffers (BatchNorm's batch counters) are taken from the last model.
    """
    if len(paths) < 2:
        raise ValueError(f"models: give at least two exported models to average, got {len(paths)}")
    if weights is None:
        weights = [1.0] * len(paths)
    if len(weights) != len(paths) or min(weights) < 0 or sum(weights) <= 0:
        raise ValueError(f"weights: expected {len(paths)} non-negative weights with a positive "
                         f"sum, got {list(weights)}")
    total = float(sum(weights))
    metadata, average = [], None
    for path, weight in zip(paths, weights):
        # One read per file: the eager model (kept for the last one, which receives the
        # average) and the metadata the members must agree on.
        model, meta = load_eager_from_export(path, with_metadata=True)
        for key in _SAME_METADATA:
            if metadata and meta.get(key) != metadata[0].get(key):
                raise ValueError(f"models: {path} has another {key} than {paths[0]} "
                                 f"({meta.get(key)} against {metadata[0].get(key)})")
        metadata.append(meta)
        state = model.state_dict()
        if average is None:
            average = {k: torch.zeros_like(v, dtype=torch.float64) for k, v in state.items()
                       if v.is_floating_point()}
        for k in average:
            average[k] += state[k].double() * (weight / total)
    # Integer buffers (BatchNorm's batch counters) stay those of the last model; they are passed
    # too, since BatchNorm resets a counter that is missing from the dict to 0.
    model.load_state_dict({k: average[k].to(v.dtype) if k in average else v
                           for k, v in state.items()}, strict=True)
    last = metadata[-1]
    provenance = dict(last.get("provenance") or {})
    provenance.pop("exported_utc", None)
    provenance["weight_average_of"] = [
        {"file": os.path.basename(p), "step": (m.get("provenance") or {}).get("step"), "weight": w}
        for p, m, w in zip(paths, metadata, weights)]
    return export_torchscript(model, model.config, out_path, gpe_frame=last["gpe_frame"],
                              provenance=provenance, union_to_h36m=last["union_to_h36m"],
                              graph=last.get("graph", "fast"))


def build_parser():
    p = argparse.ArgumentParser(
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--models", nargs="+", required=True,
                   help="exported TorchScript models of one run (e.g. runs/exports/*.pt)")
    p.add_argument("--weights", nargs="+", type=float, default=None,
                   help="one weight per model (default: equal)")
    p.add_argument("--out", required=True, help="the averaged model (TorchScript, same metadata)")
    return p


def main(argv=None):
    args = build_parser().parse_args(argv)
    torch.set_num_threads(1)
    meta = average_exports(args.models, args.out, args.weights)
    steps = [entry["step"] for entry in meta["provenance"]["weight_average_of"]]
    print(f"wrote {args.out}: the average of {len(steps)} models (steps {steps})")
    return 0
