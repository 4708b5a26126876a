#!/usr/bin/python3
"""Publish the static TFs world -> <camera>_optical_frame of a rig file (latched /tf_static).

The rig file's poses are the optical frames in the world (world_T_cam, metres, quaternion x y z w),
so each becomes one TransformStamped with header.frame_id = world_frame and child_frame_id =
the camera's frame_id. Runs as a ROS node until shut down; the rig comes from --rig or ~rig.
"""
import argparse
import math
import sys

import rospy
import tf2_ros
import yaml
from geometry_msgs.msg import TransformStamped


def rig_transforms(path, stamp=None):
    """-> list of TransformStamped (world -> optical frame) for every camera of the rig file."""
    try:
        with open(path) as f:
            rig = yaml.safe_load(f)
    except OSError as exc:
        raise ValueError(f"rig: cannot read {path}: {exc.strerror}")
    except yaml.YAMLError as exc:
        raise ValueError(f"rig: {path} is not valid YAML: {exc}")
    if not isinstance(rig, dict) or not isinstance(rig.get("cameras"), list):
        raise ValueError(f"rig: {path} has no 'cameras' list")
    world = rig.get("world_frame", "world")
    out = []
    for i, camera in enumerate(rig["cameras"]):
        name = camera.get("name", f"cameras[{i}]") if isinstance(camera, dict) else f"cameras[{i}]"
        try:
            frame = camera["frame_id"]
            translation = [float(v) for v in camera["pose"]["translation"]]
            rotation = [float(v) for v in camera["pose"]["rotation"]]
        except (KeyError, TypeError, ValueError):
            raise ValueError(f"rig: {path}: camera {name}: needs frame_id and "
                             f"pose {{translation: [x, y, z], rotation: [qx, qy, qz, qw]}}")
        norm = math.sqrt(sum(q * q for q in rotation))
        if len(translation) != 3 or len(rotation) != 4 or not abs(norm - 1.0) < 1e-3:
            raise ValueError(f"rig: {path}: camera {name}: pose needs 3 translation values and a "
                             f"unit quaternion (norm {norm:.4f})")
        t = TransformStamped()
        t.header.stamp = stamp if stamp is not None else rospy.Time(0)
        t.header.frame_id = world
        t.child_frame_id = frame
        tr = t.transform.translation
        tr.x, tr.y, tr.z = translation
        (t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z,
         t.transform.rotation.w) = [q / norm for q in rotation]
        out.append(t)
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--rig", help="rig YAML (default: the private parameter ~rig)")
    args = parser.parse_args(rospy.myargv(argv if argv is not None else sys.argv)[1:])
    rospy.init_node("rig_tf_publisher")
    path = args.rig or rospy.get_param("~rig", "")
    if not path:
        parser.error("--rig or ~rig is required")
    try:
        transforms = rig_transforms(path, rospy.Time.now())
    except ValueError as exc:
        rospy.logfatal(str(exc))
        return 2
    broadcaster = tf2_ros.StaticTransformBroadcaster()
    broadcaster.sendTransform(transforms)
    rospy.loginfo("rig_tf_publisher: %d static transforms from %s: %s", len(transforms), path,
                  ", ".join(f"{t.header.frame_id} -> {t.child_frame_id}" for t in transforms))
    rospy.spin()
    return 0


if __name__ == "__main__":
    sys.exit(main())
