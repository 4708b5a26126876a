#!/usr/bin/python3
"""Play a bag into the transfusion_pose graph once the graph is ready, and leave no sim time.

`rosbag play -d DELAY` guesses how long the model takes to load (5.6 s measured on 2 cores, and
38 of 100 frames were lost at the default 2 s). This node instead waits until the pair nodelet
advertises every camera's keypoints and the triangulation nodelet its skeleton (the model is
loaded), and until every image topic of the rig has a subscriber, then runs `rosbag play --clock`
with the given arguments, paused until the graph is connected to every image and camera_info
topic of the paired cameras (the player's own bus info says so), and ~wait_for_node to the
keypoints and skeleton (20 s at most), so neither a pair nor the recorder misses the first
frames. On shutdown it deletes /use_sim_time, which replay.launch set, so a live launch after it
does not run on a stopped clock.

Private parameters: ~bag (required), ~rig (required), ~play_args (extra rosbag play arguments,
e.g. "--loop -r 0.5"), ~timeout (s to wait for the graph, default 120), ~wait_for_node (a node,
e.g. a rostest's, that must also be subscribed to every camera_info topic before playing: a
recorder that connects late would miss the first frames).
"""
import os
import shlex
import subprocess
import sys
import time
from xmlrpc.client import ServerProxy

import rosgraph
import rospy
from std_srvs.srv import SetBool

from transfusion_pose.rig import load_rig


def rig_topics(rig):
    """(keypoints, image, camera_info) topics of the cameras in a pair: those with keypoints."""
    fused = [c for c in rig.cameras if any(c.name in pair for pair in rig.pairs)]
    return ([f"/{c.name}/keypoints" for c in fused], [c.image_topic for c in fused],
            [c.camera_info_topic for c in fused])


def read_inputs(bag, rig_path, timeout, play_args=""):
    """(error, rig): error is None or a sentence naming the parameter and file that is wrong,
    checked before waiting for the graph so that a typo is reported at once and not after the
    model has loaded. The rig is read as the nodelets read it (load_rig): a rig they refuse is
    refused here, not waited for until the timeout."""
    if not bag or not rig_path:
        return "~bag and ~rig are required", None
    if not os.path.isfile(bag):
        hint = ("" if os.path.isabs(bag) else
                f" (relative to the node's directory {os.getcwd()}; give an absolute path)")
        return f"~bag: no such file: {bag}{hint}", None
    try:
        rig = load_rig(rig_path)
    except (OSError, ValueError) as e:  # load_rig's messages name the file and the key
        return f"~rig: {e}", None
    if not rig_topics(rig)[0]:
        return f"~rig: {rig_path} has no camera in a pair (nothing to wait for)", None
    try:
        if not float(timeout) > 0:
            raise ValueError
    except (TypeError, ValueError):
        return f"~timeout: expected seconds > 0, got {timeout!r}", None
    try:
        shlex.split(play_args)
    except ValueError as e:
        return f"~play_args: cannot split {play_args!r}: {e}", None
    return None, rig


def poll(missing_now, timeout, stopped, period, missing=()):
    """The loop of every wait here: ("ready", []) once missing_now() names nothing, ("timeout",
    what it named last) after `timeout` s, ("shutdown", the same) when stopped() comes first."""
    deadline = time.time() + timeout
    missing = list(missing)
    while time.time() < deadline:
        if stopped():
            return "shutdown", missing
        missing = missing_now()
        if not missing:
            return "ready", []
        time.sleep(period)
    return "timeout", missing


def publishers_of(master, topics):
    """The nodes that publish any of `topics`."""
    publishers = dict(master.getSystemState()[0])
    return {n for t in topics for n in publishers.get(t, [])}


def wait_for_graph(outputs, inputs, timeout, node="", node_topics=(), master=None,
                   stopped=rospy.is_shutdown, period=0.2):
    """("ready", []) once every output topic is advertised, every input topic has a subscriber
    and `node` (if given) subscribes to every one of node_topics; ("timeout", missing) after
    `timeout` s; ("shutdown", missing) when the node is shut down first (e.g. the launch is
    stopped while the model loads: no error then). `master` answers getSystemState()."""
    master = master or rosgraph.Master(rospy.get_name())

    def missing_now():
        published, subscribed, _ = master.getSystemState()
        advertised = {t for t, _ in published}
        listened = {t for t, nodes in subscribed if nodes}
        by_node = {t for t, nodes in subscribed if node in nodes}
        missing = [t for t in outputs if t not in advertised]
        missing += [t for t in inputs if t not in listened]
        if node:
            missing += [f"{node} on {t}" for t in node_topics if t not in by_node]
        return missing
    return poll(missing_now, timeout, stopped, period)


def wait_for_connections(topics, timeout, exclude=(), to=None, master=None, bus_info=None,
                         stopped=rospy.is_shutdown, period=0.1):
    """("ready", []) once a node not in `exclude` (or the node `to`) is connected to the publisher
    of every topic (its bus info lists an outbound, connected link to that node), ("timeout",
    missing) after `timeout` s, ("shutdown", missing). The bag waits paused meanwhile: a recorder
    that subscribes to the camera_info topics lets `rosbag play --wait-for-subscribers` start
    while a pair's synchroniser is not yet connected (seen in a CI run: one pair without the
    first 37 of 60 sets). `bus_info(node)` answers the node's getBusInfo list."""
    master = master or rosgraph.Master(rospy.get_name())
    if bus_info is None:
        def bus_info(node):
            return ServerProxy(master.lookupNode(node)).getBusInfo(rospy.get_name())[2]

    def missing_now():
        connected = set()
        for node in publishers_of(master, topics):
            try:
                info = bus_info(node)
            except Exception:  # a node going away between the two calls
                continue
            # (connection id, destination caller id, direction, transport, topic, connected, ...)
            connected |= {e[4] for e in info if e[2] == "o" and e[5] and
                          (e[1] == to if to else e[1] not in exclude)}
        return [t for t in topics if t not in connected]
    return poll(missing_now, timeout, stopped, period, missing=topics)


def player_node(topics, before, master=None, timeout=30.0, period=0.1):
    """The node that started publishing `topics` (the rosbag player: its name is anonymous), or
    None after `timeout` s. `before`: the publishers of those topics before it started."""
    master = master or rosgraph.Master(rospy.get_name())
    new = set()

    def missing_now():
        new.update(publishers_of(master, topics) - set(before))
        return [] if new else list(topics)
    poll(missing_now, timeout, rospy.is_shutdown, period)
    return sorted(new)[0] if new else None


def start_when_connected(topics, before, exclude, recorder="", outputs=(), timeout=20.0):
    """Unpauses the player once the graph is connected to every one of `topics` and `recorder`
    (if any) to every one of `outputs` (or after `timeout` s, with a warning naming what is not
    connected)."""
    node = player_node(topics, before)
    if node is None:
        rospy.logwarn("play_when_ready: no player publishes %s; not waiting for connections",
                      topics[0])
        return
    t0 = time.time()
    status, missing = wait_for_connections(topics, timeout, exclude)
    if status == "ready" and recorder:
        status, missing = wait_for_connections(outputs, max(0.0, timeout - (time.time() - t0)),
                                               to=recorder)
        missing = [f"{recorder} on {t}" for t in missing]
    if status == "timeout":
        rospy.logwarn("play_when_ready: after %.0f s not connected: %s; playing anyway", timeout,
                      ", ".join(missing))
    if status == "shutdown":
        return
    service = f"{node}/pause_playback"
    try:
        rospy.wait_for_service(service, timeout=10.0)
        rospy.ServiceProxy(service, SetBool)(False)
        rospy.loginfo("play_when_ready: graph connected to the bag's inputs after %.2f s; "
                      "playing", time.time() - t0)
    except (rospy.ROSException, rospy.ServiceException) as e:
        rospy.logerr("play_when_ready: cannot unpause %s (%s); press space in its terminal",
                     node, e)


def main():
    if any(a in ("-h", "--help") for a in rospy.myargv()[1:]):
        print(__doc__)  # a node of private parameters: no argparse, but --help as the other scripts
        return 0
    rospy.init_node("play_when_ready")
    # First, so that /use_sim_time goes also when the node stops on a bad parameter.
    rospy.on_shutdown(lambda: rosgraph.Master(rospy.get_name()).deleteParam("/use_sim_time")
                      if rosgraph.Master(rospy.get_name()).hasParam("/use_sim_time") else None)
    bag, rig_path = rospy.get_param("~bag", ""), rospy.get_param("~rig", "")
    timeout, play_args = rospy.get_param("~timeout", 120.0), rospy.get_param("~play_args", "")
    error, rig = read_inputs(bag, rig_path, timeout, play_args)
    if error:
        rospy.logfatal("play_when_ready: %s; not playing", error)
        return 2
    timeout, play_args = float(timeout), shlex.split(play_args)
    keypoints, images, infos = rig_topics(rig)
    node = rospy.get_param("~wait_for_node", "").strip()
    t0 = time.time()
    status, missing = wait_for_graph(keypoints + ["/triangulation/skeleton"], images, timeout,
                                     node, infos)
    if status == "shutdown":
        rospy.loginfo("play_when_ready: shut down after %.1f s, before the graph was up; not "
                      "playing %s", time.time() - t0, bag)
        return 0
    if status == "timeout":
        rospy.logfatal("play_when_ready: the graph is not up after %.0f s (missing %s); not playing %s",
                       timeout, ", ".join(missing), bag)
        return 1
    rospy.loginfo("play_when_ready: graph ready after %.1f s; playing %s", time.time() - t0, bag)
    # Paused until the graph is connected to every input topic (unless the user asked to start
    # paused: then the user's key or service call starts it).
    hold = "--pause" not in play_args
    before = publishers_of(rosgraph.Master(rospy.get_name()), images)
    player = subprocess.Popen(["rosbag", "play", "--clock"] + (["--pause"] if hold else []) +
                              play_args + [bag])
    if hold:
        start_when_connected(images + infos, before, {node, rospy.get_name(), "/rosout"}, node,
                             keypoints + ["/triangulation/skeleton"])
    while player.poll() is None and not rospy.is_shutdown():
        time.sleep(0.2)
    if player.poll() is None:
        player.terminate()
        player.wait(5)
    return player.returncode or 0


if __name__ == "__main__":
    sys.exit(main())
