#!/usr/bin/python3
"""Publish the static TFs world -> <camera>_optical_frame of a rig file (latched /tf_static).

The rig file's poses are the optical frames in the world (world_T_cam, metres, quaternion x y z w),
so each becomes one TransformStamped with header.frame_id = world_frame and child_frame_id =
the camera's frame_id. Runs as a ROS node until shut down; the rig comes from --rig or ~rig.
"""
import argparse
import sys

import rospy
import tf2_ros
from geometry_msgs.msg import TransformStamped

from transfusion_pose.camera_model import matrix_to_quaternion
from transfusion_pose.rig import load_rig


def rig_transforms(path, stamp=None):
    """-> list of TransformStamped (world -> optical frame) for every camera of the rig file,
    validated by the same loader as everything else (rig.py, the twin of rig.cpp)."""
    rig = load_rig(path)  # ValueError naming the file, camera and key
    out = []
    for camera in rig.cameras:
        m = camera.model
        t = TransformStamped()
        t.header.stamp = stamp if stamp is not None else rospy.Time(0)
        t.header.frame_id = rig.world_frame
        t.child_frame_id = camera.frame_id
        tr = t.transform.translation
        tr.x, tr.y, tr.z = (float(v) for v in m.C)  # world_T_cam: the centre, R^T
        (t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z,
         t.transform.rotation.w) = (float(v) for v in matrix_to_quaternion(m.R.T))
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
