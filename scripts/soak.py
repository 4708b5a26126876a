#!/usr/bin/python3
"""Soak: the live graph on a looped bag for minutes, watching what a long deployment would show.

Starts `roslaunch transfusion_pose replay.launch loop:=true` (a master too, if none is running),
waits out a warm-up, then samples the nodelet manager every --sample s: resident memory, threads,
open file descriptors, and counts skeletons, bag loops (skeleton stamps going back) and the
WARN/ERROR lines on /rosout. Prints a summary (RSS range after warm-up, skeletons per minute, WARN
lines per loop and the most frequent ones), writes it as JSON (--out) and plots RSS and the
skeleton rate (--plot).

  source build/devel/setup.bash
  /usr/bin/python3 scripts/soak.py --bag build/test_data/main.bag --rig build/test_data/rig.yaml \\
      --model build/test_data/model.pt --minutes 10 --out soak.json --plot soak.png
"""
import argparse
import collections
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
import xmlrpc.client

MANAGER = "/transfusion_pose_manager"
SKELETON_TOPIC = "/triangulation/skeleton"


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--bag", required=True, help="bag to loop (images + camera_info per camera)")
    p.add_argument("--rig", required=True, help="rig file of the bag's cameras")
    p.add_argument("--model", default=None, help="model .pt (default: the launch file's)")
    p.add_argument("--minutes", type=float, default=10.0, help="measured time after the warm-up")
    p.add_argument("--warmup", type=float, default=60.0, help="s before measuring (allocations settle)")
    p.add_argument("--sample", type=float, default=10.0, help="s between samples of the manager")
    p.add_argument("--rate", type=float, default=1.0, help="bag playback rate")
    p.add_argument("--out", default=None, help="write the summary and samples as JSON here")
    p.add_argument("--plot", default=None, help="PNG of RSS and skeletons per sample over time")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p.parse_args(argv)


def proc_sample(pid):
    """(RSS MB, threads, fds) of a live process."""
    with open(f"/proc/{pid}/status") as f:
        status = dict(line.split(":", 1) for line in f if ":" in line)
    rss_mb = int(status["VmRSS"].split()[0]) / 1024.0
    return rss_mb, int(status["Threads"]), len(os.listdir(f"/proc/{pid}/fd"))


def node_pid(name, caller):
    """The pid of a ROS node through its XML-RPC API (None while it is not registered)."""
    import rosnode
    try:
        uri = rosnode.get_api_uri(rosnode.rosgraph.Master(caller), name)
        if not uri:
            return None
        code, _, pid = xmlrpc.client.ServerProxy(uri).getPid(caller)
        return pid if code == 1 else None
    except Exception:  # not up yet
        return None


def warn_kind(text):
    """A WARN line without its numbers, so repeats of one event kind count together."""
    return re.sub(r"[-+]?\d[\d.e+-]*", "#", text)[:120]


class Watch:
    """Counts skeletons, loops and log lines from the graph, thread-safe."""

    def __init__(self):
        self.lock = threading.Lock()
        self.skeletons = 0
        self.loops = 0
        self.last_stamp = None
        self.warns = collections.Counter()
        self.errors = collections.Counter()

    def on_skeleton(self, msg):
        stamp = msg.header.stamp.to_sec()
        with self.lock:
            self.skeletons += 1
            if self.last_stamp is not None and stamp < self.last_stamp - 1.0:
                self.loops += 1
            self.last_stamp = stamp

    def on_log(self, msg):
        from rosgraph_msgs.msg import Log
        if msg.name == rospy_name():
            return
        with self.lock:
            if msg.level == Log.WARN:
                self.warns[warn_kind(msg.msg)] += 1
            elif msg.level >= Log.ERROR:
                self.errors[warn_kind(msg.msg)] += 1

    def snapshot(self):
        with self.lock:
            return self.skeletons, self.loops, sum(self.warns.values()), sum(self.errors.values())


def rospy_name():
    import rospy
    return rospy.get_name()


def summarise(samples, watch, args):
    measured = [s for s in samples if s["t"] >= args.warmup]
    if len(measured) < 2:
        raise RuntimeError("soak: fewer than two samples after the warm-up (is the graph up?)")
    first, last = measured[0], measured[-1]
    minutes = (last["t"] - first["t"]) / 60.0
    rates = [(b["skeletons"] - a["skeletons"]) * 60.0 / (b["t"] - a["t"])
             for a, b in zip(measured, measured[1:])]
    loops = last["loops"] - first["loops"]
    warns = last["warns"] - first["warns"]
    rss = [s["rss_mb"] for s in measured]
    return {
        "minutes_measured": round(minutes, 2), "warmup_s": args.warmup, "rate": args.rate,
        "rss_mb_first": first["rss_mb"], "rss_mb_last": last["rss_mb"],
        "rss_mb_range": round(max(rss) - min(rss), 2),
        "threads": [min(s["threads"] for s in measured), max(s["threads"] for s in measured)],
        "fds": [min(s["fds"] for s in measured), max(s["fds"] for s in measured)],
        "skeletons_per_minute": [round(min(rates), 1), round(max(rates), 1)],
        "skeletons": last["skeletons"] - first["skeletons"], "loops": loops,
        "warn_lines": warns, "warn_lines_per_loop": round(warns / loops, 2) if loops else None,
        "error_lines": last["errors"] - first["errors"],
        "warn_kinds": watch.warns.most_common(8), "error_kinds": watch.errors.most_common(8),
    }


def plot(samples, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    t = [s["t"] / 60.0 for s in samples]
    fig, (a, b) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    a.plot(t, [s["rss_mb"] for s in samples])
    a.set_ylabel("manager RSS (MB)")
    rate = [0.0] + [(y["skeletons"] - x["skeletons"]) * 60.0 / (y["t"] - x["t"])
                    for x, y in zip(samples, samples[1:])]
    b.plot(t, rate)
    b.set_ylabel("skeletons / min")
    b.set_xlabel("minutes since start")
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def main(argv=None):
    args = parse_args(argv)
    for path in (args.bag, args.rig) + ((args.model,) if args.model else ()):
        if not os.path.isfile(path):
            print(f"soak: {path}: no such file", file=sys.stderr)
            return 2
    launch = ["roslaunch", "transfusion_pose", "replay.launch", f"bag:={os.path.abspath(args.bag)}",
              f"rig:={os.path.abspath(args.rig)}", "loop:=true", f"rate:={args.rate:g}",
              "output:=log"]
    if args.model:
        launch.append(f"model:={os.path.abspath(args.model)}")
    graph = subprocess.Popen(launch, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT,
                             start_new_session=True)
    try:
        return run(args, graph)
    finally:
        os.killpg(graph.pid, signal.SIGINT)
        try:
            graph.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(graph.pid, signal.SIGKILL)


def run(args, graph):
    import rosgraph
    deadline = time.time() + 60
    while not rosgraph.is_master_online():
        if time.time() > deadline or graph.poll() is not None:
            print("soak: no ROS master came up", file=sys.stderr)
            return 1
        time.sleep(0.5)
    import rospy
    from rosgraph_msgs.msg import Log
    from transfusion_pose.msg import Skeleton3D
    rospy.init_node("soak", anonymous=True, disable_signals=True)
    watch = Watch()
    rospy.Subscriber(SKELETON_TOPIC, Skeleton3D, watch.on_skeleton, queue_size=200)
    rospy.Subscriber("/rosout_agg", Log, watch.on_log, queue_size=1000)
    pid, deadline = None, time.time() + 120
    while pid is None:
        if time.time() > deadline or graph.poll() is not None:
            print(f"soak: {MANAGER} did not start", file=sys.stderr)
            return 1
        pid = node_pid(MANAGER, rospy.get_name())
        time.sleep(0.5)
    total = args.warmup + 60.0 * args.minutes
    bar = None
    if not args.no_progress:
        from tqdm import tqdm
        bar = tqdm(total=int(total), unit="s", desc="soak")
    samples, start = [], time.time()
    while time.time() - start < total:
        time.sleep(args.sample)
        if graph.poll() is not None or not os.path.exists(f"/proc/{pid}"):
            print(f"soak: the manager (pid {pid}) is gone after {time.time() - start:.0f} s",
                  file=sys.stderr)
            return 1
        rss, threads, fds = proc_sample(pid)
        skeletons, loops, warns, errors = watch.snapshot()
        samples.append({"t": round(time.time() - start, 1), "rss_mb": round(rss, 2),
                        "threads": threads, "fds": fds, "skeletons": skeletons, "loops": loops,
                        "warns": warns, "errors": errors})
        if bar is not None:
            bar.n = min(int(time.time() - start), int(total))
            bar.set_postfix(rss=f"{rss:.1f}MB", skeletons=skeletons, loops=loops)
    if bar is not None:
        bar.close()
    summary = summarise(samples, watch, args)
    print(json.dumps(summary, indent=1))
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"summary": summary, "samples": samples}, f, indent=1)
    if args.plot:
        plot(samples, args.plot)
    return 0


if __name__ == "__main__":
    sys.exit(main())
