#!/usr/bin/python3
"""Write a rosbag of synthetic multi-view frames for a rig: per camera sensor_msgs/Image (bgr8)
on its image_topic and CameraInfo on its camera_info_topic (same stamp for all cameras of a
frame), the rig as static TF on /tf_static (world -> each optical frame, latched, at the start)
and the ground truth on /ground_truth/skeleton (transfusion_pose/Skeleton3D; geometry_msgs/
PoseArray if that message is not built). With --roi also a person box per camera on
/<camera>/roi (sensor_msgs/RegionOfInterest), as a perfect person detector would give: the
reference root box of the true root, clipped to the image. Stamps start at 1000 s. No ROS master
is needed."""
import argparse
import os
import sys

os.environ.setdefault("OMP_NUM_THREADS", "1")  # single-threaded BLAS, see synth/runtime.py

HERE = os.path.dirname(os.path.abspath(__file__))

import numpy as np  # noqa: E402
import rosbag  # noqa: E402
import rospy  # noqa: E402
from geometry_msgs.msg import Point, Pose, PoseArray, TransformStamped  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image, RegionOfInterest  # noqa: E402
from std_msgs.msg import Header  # noqa: E402
from tf2_msgs.msg import TFMessage  # noqa: E402
from tqdm import tqdm  # noqa: E402

import transfusion_pose  # noqa: E402
from transfusion_pose.crop import Crop  # noqa: E402
from transfusion_pose.rig import Rig, RigCamera, load_rig  # noqa: E402
from transfusion_pose.skeleton import JOINTS, UNION_TO_H36M  # noqa: E402
from transfusion_pose.synth.pose import MOTIONS  # noqa: E402
from transfusion_pose.synth.runtime import tune_for_rendering  # noqa: E402
from transfusion_pose.synth.sample import (FrameRenderer, capture_area, motion_poses,  # noqa: E402
                                           sample_world)

GT_TOPIC = "/ground_truth/skeleton"
START = 1000.0


def skeleton_message_class():
    """transfusion_pose/Skeleton3D if it is built, else None. The generated Python message lives
    in the devel space; when the source package shadows it, add the devel folder to its path."""
    try:
        from transfusion_pose.msg import Skeleton3D
        return Skeleton3D
    except ImportError:
        pass
    devel = os.path.join(HERE, "..", "build", "devel", "lib")
    for root, dirs, _ in os.walk(devel):
        if root.endswith(os.path.join("transfusion_pose")) and "msg" in dirs:
            transfusion_pose.__path__.append(root)
            try:
                from transfusion_pose.msg import Skeleton3D
                return Skeleton3D
            except ImportError:
                transfusion_pose.__path__.remove(root)
    return None


def scaled_rig(rig, width):
    """The rig with every camera resized to ``width`` pixels (aspect kept)."""
    cams = [RigCamera(c.name, c.image_topic, c.camera_info_topic, c.frame_id,
                      c.model.scaled(width / c.model.width)) for c in rig.cameras]
    return Rig(rig.world_frame, cams, list(rig.pairs))


def camera_info(cam, header):
    m = cam.model
    msg = CameraInfo(header=header, height=m.height, width=m.width,
                     distortion_model=m.distortion_model)
    msg.D = [float(v) for v in m.D]
    msg.K = [float(v) for v in m.K.reshape(-1)]
    msg.R = [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0]
    P = np.zeros((3, 4))
    P[:, :3] = m.K
    msg.P = [float(v) for v in P.reshape(-1)]
    return msg


def image_message(img, header):
    return Image(header=header, height=img.shape[0], width=img.shape[1], encoding="bgr8",
                 is_bigendian=0, step=img.shape[1] * 3, data=img.tobytes())


def roi_message(cam, root):
    """The reference square root box (what --crop gt uses offline) clipped to the image; the
    pair nodelet's ~roi_scale 1 turns it back into the same square when it is inside."""
    try:
        crop = Crop.from_root(cam.model, root, 64)
    except ValueError:
        return RegionOfInterest()  # root behind the camera: no person in this view
    half = crop.side / 2
    x0, y0 = max(0.0, crop.center[0] - half), max(0.0, crop.center[1] - half)
    x1 = min(float(cam.model.width), crop.center[0] + half)
    y1 = min(float(cam.model.height), crop.center[1] + half)
    if x1 <= x0 or y1 <= y0:
        return RegionOfInterest()  # all zero: "no person in this view"
    return RegionOfInterest(x_offset=int(round(x0)), y_offset=int(round(y0)),
                            width=int(round(x1 - x0)), height=int(round(y1 - y0)))


def static_tf(rig, stamp):
    msg = TFMessage()
    for cam in rig.cameras:
        t, q = cam.model.pose()
        tf = TransformStamped()
        tf.header = Header(stamp=stamp, frame_id=rig.world_frame)
        tf.child_frame_id = cam.frame_id
        tf.transform.translation.x, tf.transform.translation.y, tf.transform.translation.z = t
        r = tf.transform.rotation
        r.x, r.y, r.z, r.w = q
        msg.transforms.append(tf)
    return msg


def ground_truth(cls, joints17, num_views, header):
    points = [Point(*map(float, p)) for p in joints17]
    if cls is None:
        return PoseArray(header=header, poses=[Pose(position=p) for p in points])
    msg = cls()
    msg.header = header
    msg.body_id = "00000"
    msg.joint_names = list(JOINTS)
    msg.positions = points
    msg.confidence = [1.0] * len(points)
    msg.num_views = [int(n) for n in num_views]
    msg.reprojection_error = [0.0] * len(points)
    msg.root = Point(*map(float, joints17[0]))
    return msg


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--rig", required=True, help="rig YAML file")
    ap.add_argument("--out", required=True, help="output .bag")
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--rate", type=float, default=10.0, help="frames per second")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--width", type=int, help="resize every camera to this width (pixels)")
    ap.add_argument("--rig-out", metavar="RIG",
                    help="also write the rig the bag was rendered with (after --width) here, for "
                         "replay.launch rig:=RIG")
    ap.add_argument("--motion", choices=MOTIONS, default="walk")
    ap.add_argument("--occluders", action="store_true", help="put 1-4 occluders in the scene")
    ap.add_argument("--roi", action="store_true",
                    help="also write each camera's true person box on /<camera>/roi")
    ap.add_argument("--drop-camera", metavar="NAME", help="leave this camera's topics out ...")
    ap.add_argument("--drop-from", type=int, default=0, help="... from this frame index ...")
    ap.add_argument("--drop-to", type=int, help="... to this one (inclusive; default: last)")
    args = ap.parse_args()
    if args.frames < 1 or args.rate <= 0:
        ap.error("--frames must be >= 1 and --rate > 0")
    if args.width is not None and args.width < 16:
        ap.error("--width must be >= 16")
    try:
        rig = load_rig(args.rig)
    except ValueError as e:
        sys.exit(f"make_test_bag: {e}")
    if args.drop_camera is not None and args.drop_camera not in rig.names():
        ap.error(f"--drop-camera {args.drop_camera!r} is not in the rig ({rig.names()})")
    drop_to = args.frames - 1 if args.drop_to is None else args.drop_to
    if args.width:
        rig = scaled_rig(rig, args.width)
    if args.rig_out:
        from transfusion_pose.rig import save_rig
        save_rig(rig, args.rig_out)
    skeleton_cls = skeleton_message_class()
    if skeleton_cls is None:
        print("make_test_bag: WARNING: transfusion_pose/Skeleton3D is not importable (build the "
              f"package and source build/devel/setup.bash); writing {GT_TOPIC} as "
              "geometry_msgs/PoseArray", file=sys.stderr)
    tune_for_rendering()
    rng = np.random.default_rng(args.seed)
    centre, radius = capture_area(rig)
    world = sample_world(rng, rig, occluders=(1, 4) if args.occluders else 0,
                         person_xy=centre, keep_radius=radius + 0.6)
    poses = motion_poses(rng, world, args.motion, args.frames, args.rate)
    renderer = FrameRenderer(world)
    start = rospy.Time.from_sec(START)
    with rosbag.Bag(args.out, "w") as bag:
        tf = static_tf(rig, start)
        bag.write("/tf_static", tf, start, connection_header={
            "topic": "/tf_static", "type": tf._type, "md5sum": tf._md5sum,
            "message_definition": tf._full_text, "latching": "1", "callerid": "/make_test_bag"})
        for i, pose in enumerate(tqdm(poses, desc="rendering", unit="frame")):
            stamp = rospy.Time.from_sec(START + i / args.rate)
            frame = renderer.render(pose, rng)
            for cam in rig.cameras:
                if cam.name == args.drop_camera and args.drop_from <= i <= drop_to:
                    continue
                header = Header(seq=i, stamp=stamp, frame_id=cam.frame_id)
                bag.write(cam.image_topic, image_message(frame["views"][cam.name]["image"],
                                                         header), stamp)
                bag.write(cam.camera_info_topic, camera_info(cam, header), stamp)
                if args.roi:
                    bag.write(f"/{cam.name}/roi",
                              roi_message(cam, frame["joints_3d_h36m"][0]), stamp)
            vis = np.array([frame["views"][c.name]["visible"][UNION_TO_H36M]
                            for c in rig.cameras])
            bag.write(GT_TOPIC, ground_truth(skeleton_cls, frame["joints_3d_h36m"],
                                             vis.sum(axis=0),
                                             Header(seq=i, stamp=stamp,
                                                    frame_id=rig.world_frame)), stamp)
    print(f"wrote {args.out}: {args.frames} frames x {len(rig.cameras)} cameras")


if __name__ == "__main__":
    main()
