#!/usr/bin/python3
"""Plays the frames of a bag written by scripts/make_test_bag.py as a live camera rig would: per
camera the raw sensor_msgs/Image on its image_topic, the same frame as JPEG
sensor_msgs/CompressedImage on <image_topic>/compressed (what image_transport's compressed
publisher sends) and the CameraInfo, all stamped with the current time, at --rate, in a loop.
The JPEG frames are encoded once at start, so the CPU goes to the nodes under test.

--sizes prints, without a ROS master, the serialised size of each message kind (raw bgr8, JPEG
at each --quality, CameraInfo) averaged over the bag's frames and cameras, and the bandwidth
per camera at each --at rate: how the README's bandwidth table was measured."""
import argparse
import io
import json
import os
import sys
import time

import cv2
import numpy as np
import rosbag
from cv_bridge import CvBridge
from sensor_msgs.msg import CompressedImage

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from graph_recorder import load_rig_cameras  # noqa: E402


def read_frames(bag_path, cameras):
    """-> [{camera name: (Image, CameraInfo)}] of the instants that have every camera, in order."""
    topics = {}
    for c in cameras:
        topics[c["image_topic"]] = ("image", c["name"])
        topics[c["camera_info_topic"]] = ("info", c["name"])
    by_stamp = {}
    with rosbag.Bag(bag_path) as bag:
        for topic, msg, _ in bag.read_messages(topics=list(topics)):
            kind, name = topics[topic]
            by_stamp.setdefault(msg.header.stamp.to_nsec(), {})[(kind, name)] = msg
    frames = []
    for stamp in sorted(by_stamp):
        got = by_stamp[stamp]
        if len(got) == 2 * len(cameras):
            frames.append({c["name"]: (got[("image", c["name"])], got[("info", c["name"])])
                           for c in cameras})
    return frames


def jpeg(bridge, image, quality):
    bgr = bridge.imgmsg_to_cv2(image, "bgr8")
    ok, data = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return CompressedImage(header=image.header, format="bgr8; jpeg compressed bgr8",
                           data=data.tobytes())


def serialised_size(msg):
    buf = io.BytesIO()
    msg.serialize(buf)
    return buf.tell()


def report_sizes(frames, qualities, rates):
    bridge = CvBridge()
    sizes = {"raw": [], "camera_info": []}
    for q in qualities:
        sizes[f"jpeg{q}"] = []
    width = height = 0
    for frame in frames:
        for image, info in frame.values():
            width, height = image.width, image.height
            sizes["raw"].append(serialised_size(bridge.cv2_to_imgmsg(
                bridge.imgmsg_to_cv2(image, "bgr8"), "bgr8")))
            sizes["camera_info"].append(serialised_size(info))
            for q in qualities:
                sizes[f"jpeg{q}"].append(serialised_size(jpeg(bridge, image, q)))
    info_bytes = float(np.mean(sizes["camera_info"]))
    out = {"width": width, "height": height, "messages": len(sizes["raw"]),
           "camera_info_bytes": round(info_bytes)}
    for kind in ["raw"] + [f"jpeg{q}" for q in qualities]:
        mean = float(np.mean(sizes[kind]))
        out[kind] = {"bytes_per_message": round(mean),
                     "min": int(np.min(sizes[kind])), "max": int(np.max(sizes[kind]))}
        for r in rates:
            # image + camera_info per frame; Mbit/s = 10^6 bit/s
            out[kind][f"Mbit_s_at_{r:g}Hz"] = round((mean + info_bytes) * r * 8 / 1e6, 2)
    print(json.dumps(out))


def publish(frames, cameras, rate, quality, duration):
    import rospy
    from graph_recorder import camera_publishers
    bridge = CvBridge()
    pubs = camera_publishers(cameras)
    encoded = [{n: jpeg(bridge, image, quality) for n, (image, _) in f.items()} for f in frames]
    rospy.loginfo("frame_publisher: %d frames of %d cameras at %.1f Hz, JPEG quality %d",
                  len(frames), len(cameras), rate, quality)
    end = time.time() + duration
    ticker = rospy.Rate(rate)
    i = 0
    while not rospy.is_shutdown() and time.time() < end:
        index = i % len(frames)
        stamp = rospy.Time.now()
        for c in cameras:
            n = c["name"]
            image, info = frames[index][n]
            compressed = encoded[index][n]
            image.header.stamp = info.header.stamp = compressed.header.stamp = stamp
            pubs[("image", n)].publish(image)
            pubs[("jpeg", n)].publish(compressed)
            pubs[("info", n)].publish(info)
        i += 1
        ticker.sleep()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bag", required=True, help="bag of scripts/make_test_bag.py")
    ap.add_argument("--rig", required=True, help="rig file of the bag's cameras")
    ap.add_argument("--rate", type=float, default=5.0, help="frames per second")
    ap.add_argument("--quality", type=int, nargs="+", default=[95],
                    help="JPEG quality (publishing: the first)")
    ap.add_argument("--duration", type=float, default=600.0,
                    help="stop after this many seconds (a test must never leave it running)")
    ap.add_argument("--sizes", action="store_true",
                    help="print message sizes and bandwidth instead of publishing")
    ap.add_argument("--at", type=float, nargs="+", default=[30.0, 10.0],
                    help="--sizes: frame rates to give the bandwidth at")
    args, _ = ap.parse_known_args()  # roslaunch-style remappings pass through
    _, cameras = load_rig_cameras(args.rig)
    frames = read_frames(args.bag, cameras)
    if not frames:
        sys.exit(f"frame_publisher: no complete frame in {args.bag}")
    if args.sizes:
        report_sizes(frames, args.quality, args.at)
        return
    import rospy
    rospy.init_node("frame_publisher")
    publish(frames, cameras, args.rate, args.quality[0], args.duration)


if __name__ == "__main__":
    main()
