#!/usr/bin/python3
"""Import a multi-camera calibration into a transfusion_pose rig file.

One sub-command per source (conventions in src/transfusion_pose/rig_import.py):
  kalibr   Kalibr camchain.yaml (world = cam0's optical frame, or --reference imu)
  ros      ROS camera_calibration YAMLs + an extrinsics YAML (format: ros --help)
  opencv   OpenCV FileStorage YAML/XML files (K, D, R, T: X_cam = R X_world + T)
  toml     Pose2Sim / anipose Calib.toml (rotation Rodrigues, translation world -> camera)

The rig is loaded back with the project's loader before the tool reports success. Fusion pairs
are neighbours (optical-axis angle + baseline, each camera in one pair) unless --pairs is given.
"""
import argparse
import sys

from transfusion_pose import rig_import  # noqa: E402

UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}


def _image_size(text):
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH, e.g. 1920x1080, got {text!r}") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"image size must be positive, got {text!r}")
    return w, h


def _common(p):
    p.add_argument("--out", required=True, help="rig YAML to write; calibrations go to "
                                                "<dir>/<stem>/<camera>.yaml")
    p.add_argument("--inline", action="store_true", help="put the intrinsics into the rig file")
    p.add_argument("--pairs", help="fusion pairs a:b,c:d (default: chosen as neighbours)")
    p.add_argument("--world-frame", default=None, help="world frame name (default: world, or "
                                                       "the extrinsics file's world_frame)")
    p.add_argument("--world-from-ref", nargs=7, type=float, metavar="V",
                   help="tx ty tz qx qy qz qw: pose of the source's reference frame (Kalibr: "
                        "cam0 or the IMU; others: their world) in the rig's world, metres")


def _units(p, default="m"):
    p.add_argument("--units", choices=sorted(UNITS), default=default,
                   help=f"unit of the file's translations (default {default})")


def build_parser():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     epilog=__doc__.split("\n\n", 1)[1],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="source", required=True, metavar="SOURCE")

    p = sub.add_parser("kalibr", help="Kalibr camchain.yaml",
                       description="Kalibr camchain.yaml (pinhole + radtan/none cameras). "
                                   "T_cn_cnm1 maps cam n-1 into cam n coordinates; they are "
                                   "chained so every pose is relative to cam0.")
    p.add_argument("camchain", help="camchain.yaml (or camchain-imucam.yaml)")
    p.add_argument("--reference", choices=("cam0", "imu"), default="cam0",
                   help="frame the rig's world starts from (imu: needs cam0's T_cam_imu)")
    _common(p)

    p = sub.add_parser("ros", help="ROS camera_calibration YAMLs + extrinsics YAML",
                       description="ROS camera_calibration YAMLs named by an extrinsics file.",
                       epilog=rig_import.EXTRINSICS_FORMAT,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("extrinsics", help="extrinsics YAML (format below)")
    _common(p)

    p = sub.add_parser("opencv", help="OpenCV FileStorage YAML/XML",
                       description="OpenCV FileStorage files: one camera per file (K, D, R, T, "
                                   "image_size or image_width/image_height, camera_name) or "
                                   "several (names: [...], K_<name>, D_<name>, ...; split files "
                                   "such as intri.yml + extri.yml are merged). R is 3x3 or a "
                                   "Rodrigues vector; X_cam = R X_world + T.")
    p.add_argument("files", nargs="+", help="FileStorage .yml/.yaml/.xml files")
    p.add_argument("--image-size", type=_image_size, metavar="WxH",
                   help="image size for cameras whose file has none")
    _units(p)
    _common(p)

    p = sub.add_parser("toml", help="Pose2Sim / anipose Calib.toml",
                       description="Pose2Sim / anipose calibration TOML: one table per camera "
                                   "(name, size [w, h], matrix, distortions, rotation "
                                   "(Rodrigues), translation; X_cam = R X_world + t). Pose2Sim "
                                   "writes metres; anipose uses the board's unit (often mm).")
    p.add_argument("calib", help="Calib.toml")
    _units(p)
    _common(p)
    return parser


def run(args):
    world_frame = args.world_frame
    if args.source == "kalibr":
        cameras = rig_import.import_kalibr(args.camchain, reference=args.reference)
        source = args.camchain
    elif args.source == "ros":
        cameras, file_frame = rig_import.import_ros(args.extrinsics)
        world_frame = world_frame or file_frame
        source = args.extrinsics
    elif args.source == "opencv":
        cameras = rig_import.import_opencv(args.files, UNITS[args.units], args.image_size)
        source = " ".join(args.files)
    else:
        cameras = rig_import.import_toml(args.calib, UNITS[args.units])
        source = args.calib
    world_T_ref = rig_import.world_T_ref_from_args(args.world_from_ref) \
        if args.world_from_ref is not None else None
    rig = rig_import.make_rig(cameras, args.pairs, world_frame or "world", world_T_ref)
    header = (f"Imported by scripts/import_rig.py {args.source} from {source}.\n"
              "Poses: optical frame in the world (world_T_cam), metres.")
    return rig, rig_import.write_rig(rig, args.out, inline_intrinsics=args.inline, header=header)


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        rig, written = run(args)
    except ValueError as e:  # user errors: one line naming file, camera and key; no traceback
        parser.exit(2, f"import_rig.py: error: {e}\n")
    except OSError as e:
        parser.exit(2, f"import_rig.py: error: {e.filename}: {e.strerror}\n")
    for path in written:
        print(path)
    print(f"{len(rig.cameras)} cameras, pairs: "
          f"{', '.join(f'{a}:{b}' for a, b in rig.pairs)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
