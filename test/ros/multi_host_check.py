#!/usr/bin/python3
"""The checking node of test/ros/multi_host_netns.sh, run on the master's network namespace:
records /triangulation/skeleton and every camera's keypoints while both pair hosts run (phase 1),
then kills every process of the second pair host's namespace at once, as if that host died, and
records again (phase 2). Asserts that phase 1 triangulates most instants from all the rig's
views, that phase 2 goes on with the remaining pair's views only, and prints the skeleton rate
and views per skeleton of both phases and the bytes per second the first pair host received.
Exits 0 when every check passed."""
import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time

import rospy

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from graph_recorder import SKELETON_TOPIC, load_rig_cameras  # noqa: E402

from transfusion_pose.msg import Keypoints2D, Skeleton3D  # noqa: E402


class Recorder:
    def __init__(self, cameras):
        self.lock = threading.Lock()
        self.skeletons = []                          # [(wall, max num_views)]
        self.keypoints = {c: [] for c in cameras}    # camera -> [(wall, stamp ns)]
        rospy.Subscriber(SKELETON_TOPIC, Skeleton3D, self._on_skeleton, queue_size=50)
        for c in cameras:
            rospy.Subscriber(f"/{c}/keypoints", Keypoints2D,
                             lambda m, c=c: self._on_keypoints(c, m), queue_size=50)

    def _on_skeleton(self, msg):
        with self.lock:
            self.skeletons.append((time.time(), max(msg.num_views, default=0)))

    def _on_keypoints(self, camera, msg):
        with self.lock:
            self.keypoints[camera].append((time.time(), msg.header.stamp.to_nsec()))

    def window(self, start, end):
        with self.lock:
            views = [v for t, v in self.skeletons if start <= t < end]
            keypoints = {c: [(t, s) for t, s in ts if start <= t < end]
                         for c, ts in self.keypoints.items()}
        return views, keypoints


def arrival_spread(keypoints):
    """Per instant that every camera reported: last minus first keypoints receipt, s. What the
    triangulation's ~max_wait must cover for it to wait for every host."""
    first, last, count = {}, {}, {}
    for per_camera in keypoints.values():
        for wall, stamp in per_camera:
            first[stamp] = min(first.get(stamp, wall), wall)
            last[stamp] = max(last.get(stamp, wall), wall)
            count[stamp] = count.get(stamp, 0) + 1
    spread = sorted(last[s] - first[s] for s in count if count[s] == len(keypoints))
    if not spread:
        return {}
    return {"instants": len(spread), "median_ms": round(1000 * spread[len(spread) // 2]),
            "p90_ms": round(1000 * spread[int(0.9 * (len(spread) - 1))]),
            "max_ms": round(1000 * spread[-1])}


def wait_until(predicate, timeout, what):
    deadline = time.time() + timeout
    while not predicate():
        if time.time() > deadline or rospy.is_shutdown():
            raise AssertionError(f"timeout after {timeout:.0f} s: {what}")
        time.sleep(0.2)


def rx_bytes(netns, interface):
    out = subprocess.run(["ip", "netns", "exec", netns, "cat",
                          f"/sys/class/net/{interface}/statistics/rx_bytes"],
                         capture_output=True, text=True, timeout=10, check=True)
    return int(out.stdout)


def kill_namespace(netns):
    """SIGKILL every process of the namespace (all started by the test): the host dies."""
    out = subprocess.run(["ip", "netns", "pids", netns], capture_output=True, text=True,
                         timeout=10, check=True)
    pids = [int(p) for p in out.stdout.split()]
    for pid in pids:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    return pids


def summary(views, keypoints, seconds):
    return {"skeletons": len(views), "rate_hz": round(len(views) / seconds, 2),
            "mean_views": round(sum(views) / len(views), 2) if views else 0.0,
            "views_histogram": {str(v): views.count(v) for v in sorted(set(views))},
            "keypoints_per_camera": {c: len(k) for c, k in keypoints.items()}}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rig", required=True)
    ap.add_argument("--rate", type=float, required=True, help="the frame publisher's rate, Hz")
    ap.add_argument("--phase", type=float, default=12.0, help="seconds recorded per phase")
    ap.add_argument("--start-timeout", type=float, default=100.0,
                    help="s for the first skeleton with every view (model loads, localiser)")
    ap.add_argument("--kill-netns", required=True, help="namespace of the pair host to kill")
    ap.add_argument("--kill-cameras", nargs="+", required=True, help="that host's cameras")
    ap.add_argument("--rx-netns", required=True, help="namespace of the surviving pair host")
    ap.add_argument("--rx-interface", required=True, help="its network interface")
    ap.add_argument("--rx-cameras", type=int, default=2, help="cameras that host receives")
    ap.add_argument("--settle", type=float, default=3.0,
                    help="s after the kill before phase 2 (triangulation ~camera_timeout 1 s)")
    args, _ = ap.parse_known_args()
    rospy.init_node("multi_host_check", disable_signals=True)
    _, cameras = load_rig_cameras(args.rig)
    names = [c["name"] for c in cameras]
    rec = Recorder(names)
    failures = []

    def check(ok, message):
        print(("ok: " if ok else "FAILED: ") + message, flush=True)
        if not ok:
            failures.append(message)

    wait_until(lambda: any(v == len(names) for _, v in rec.skeletons), args.start_timeout,
               f"no skeleton with all {len(names)} views on {SKELETON_TOPIC}")
    time.sleep(2.0)  # the track is established, the startup backlog gone

    start = time.time()
    rx0 = rx_bytes(args.rx_netns, args.rx_interface)
    time.sleep(args.phase)
    rx1 = rx_bytes(args.rx_netns, args.rx_interface)
    end = time.time()
    views1, keypoints1 = rec.window(start, end)
    phase1 = summary(views1, keypoints1, end - start)
    phase1["keypoints_arrival_spread"] = arrival_spread(keypoints1)
    phase1["pair_host_rx_bytes_per_s"] = round((rx1 - rx0) / (end - start))
    phase1["pair_host_rx_bytes_per_s_per_camera"] = round((rx1 - rx0) / (end - start)
                                                          / args.rx_cameras)
    print("phase 1 (both pair hosts): " + json.dumps(phase1), flush=True)
    expected = args.rate * (end - start)
    check(len(views1) >= 0.5 * expected,
          f"phase 1: {len(views1)} skeletons for {expected:.0f} published instants (>= 50 %)")
    full = sum(v == len(names) for v in views1)
    check(views1 and full >= 0.75 * len(views1),
          f"phase 1: {full} of {len(views1)} skeletons with all {len(names)} views (>= 75 %)")

    pids = kill_namespace(args.kill_netns)
    print(f"killed the {len(pids)} processes of {args.kill_netns}", flush=True)
    time.sleep(args.settle)
    start = time.time()
    time.sleep(args.phase)
    end = time.time()
    views2, keypoints2 = rec.window(start, end)
    phase2 = summary(views2, keypoints2, end - start)
    print("phase 2 (one pair host): " + json.dumps(phase2), flush=True)
    expected = args.rate * (end - start)
    check(len(views2) >= 0.5 * expected,
          f"phase 2: {len(views2)} skeletons for {expected:.0f} published instants (>= 50 %)")
    # 2 views each, but an instant the person localiser found empty (its keypoints all invalid,
    # published without joints on purpose) counts 0: at most a few of those.
    with_joints = [v for v in views2 if v > 0]
    check(with_joints and max(with_joints) == 2 and min(with_joints) == 2 and
          len(with_joints) >= 0.9 * len(views2),
          f"phase 2: the skeletons from the remaining pair's 2 views ({phase2['views_histogram']})")
    silent = {c: len(keypoints2[c]) for c in args.kill_cameras}
    check(not any(silent.values()), f"phase 2: no keypoints of the dead host's cameras {silent}")
    print("multi_host_check: " + ("PASSED" if not failures else f"{len(failures)} FAILED"),
          flush=True)
    rospy.signal_shutdown("done")
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
