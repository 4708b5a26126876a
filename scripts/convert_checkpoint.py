#!/usr/bin/python3
"""Convert an official TransFusion checkpoint (.pth / .pth.tar) into the exported TorchScript model.

Accepts a plain state_dict, {'state_dict': ...} and 'module.'-prefixed keys; loads strictly and
exits non-zero, listing every missing/unexpected/mis-shaped key, when the file does not fit.
"""
import argparse
import sys

from transfusion_pose.export import (EXPORT_GRAPHS, GPE_FRAMES, CheckpointError,  # noqa: E402
                                     convert_checkpoint, parse_provenance)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--checkpoint", required=True, help="official model_best.pth.tar or similar")
    parser.add_argument("--out", required=True, help="output TorchScript archive (e.g. model.pt)")
    parser.add_argument("--image-size", type=int, default=256, help="crop size in px (default 256)")
    parser.add_argument("--gpe-frame", choices=GPE_FRAMES, default="world",
                        help="frame of the rays the checkpoint was trained on (official: world)")
    parser.add_argument("--no-fusion", action="store_true",
                        help="single-view TransPose checkpoint (views do not attend to each other)")
    parser.add_argument("--heads", type=int, default=8, help="attention heads (official 8)")
    parser.add_argument("--graph", choices=sorted(EXPORT_GRAPHS), default="fast",
                        help="traced graph: fast (oneDNN rewrites, default) or reference (model forward)")
    parser.add_argument("--provenance", type=parse_provenance, default="{}",
                        help="JSON object stored as metadata provenance (training data, steps, ...)")
    args = parser.parse_args(argv)
    provenance = args.provenance
    try:
        metadata = convert_checkpoint(args.checkpoint, args.out, image_size=args.image_size,
                                      gpe_frame=args.gpe_frame, fusion=not args.no_fusion,
                                      heads=args.heads, provenance=provenance, graph=args.graph)
    except (CheckpointError, ValueError) as exc:
        print(f"convert_checkpoint: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.out}: image_size {metadata['image_size']}, channels {metadata['channels']}, "
          f"gpe_frame {metadata['gpe_frame']}, fusion {metadata['fusion']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
