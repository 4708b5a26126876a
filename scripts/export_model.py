#!/usr/bin/python3
"""Export a TransFusion model (seeded random weights, or a checkpoint) to TorchScript for C++.

Random weights are for benchmarks and parity tests only; use convert_checkpoint.py for official
checkpoints. --weights accepts any state_dict file that fits the chosen configuration.
"""
import argparse
import os
import sys

from transfusion_pose.export import (EXPORT_GRAPHS, GPE_FRAMES, CheckpointError,  # noqa: E402
                                     export_torchscript,
                                     model_from_state_dict, parse_provenance,
                                     read_checkpoint_state_dict)
from transfusion_pose.model import (ATTENTION_MODES, GPE_MODES, TransFusion,  # noqa: E402
                                    TransFusionConfig, randomize_weights)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", required=True, help="output TorchScript archive")
    parser.add_argument("--image-size", type=int, default=256)
    parser.add_argument("--channels", type=int, default=20)
    parser.add_argument("--gpe", choices=GPE_MODES, default="geometry")
    parser.add_argument("--gpe-frame", choices=GPE_FRAMES, default=None,
                        help="default: world with the GPE, none without")
    parser.add_argument("--no-fusion", action="store_true", help="single-view TransPose baseline")
    parser.add_argument("--attention", choices=ATTENTION_MODES, default="mha",
                        help="attention implementation traced into the archive (same weights)")
    parser.add_argument("--graph", choices=sorted(EXPORT_GRAPHS), default="fast",
                        help="traced graph: fast (oneDNN rewrites, default) or reference (model forward)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random weights")
    parser.add_argument("--weights", default=None, help="state_dict / checkpoint to load instead")
    parser.add_argument("--provenance", type=parse_provenance, default="{}",
                        help="JSON object stored in the metadata")
    args = parser.parse_args(argv)
    provenance = args.provenance
    gpe_frame = args.gpe_frame or ("world" if args.gpe == "geometry" else "none")
    try:
        config = TransFusionConfig(image_size=args.image_size, channels=args.channels, gpe=args.gpe,
                                   fusion=not args.no_fusion, attention=args.attention)
        if args.weights:
            model = model_from_state_dict(read_checkpoint_state_dict(args.weights), config,
                                          args.weights)
            provenance.setdefault("source", os.path.abspath(args.weights))
        else:
            model = randomize_weights(TransFusion(config), args.seed).eval()
            provenance.setdefault("source", f"random weights, seed {args.seed} (not trained)")
        export_torchscript(model, config, args.out, gpe_frame=gpe_frame, provenance=provenance,
                           graph=args.graph)
    except (CheckpointError, ValueError) as exc:
        print(f"export_model: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.out} ({config})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
