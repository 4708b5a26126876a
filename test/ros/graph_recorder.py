#!/usr/bin/python3
"""Shared part of the rostest nodes: waits until the transfusion_pose graph is up, then records
what it publishes while the bag plays (camera_info receipts as the input stamps, Keypoints2D,
Skeleton3D, markers, diagnostics, ground truth) with wall-clock receipt times. It also subscribes
to the person ROIs, unrecorded, so that `rosbag play --wait-for-subscribers` starts when no nodelet
uses them (without ~use_roi)."""
import threading
import time

import rosgraph
import rospy
import tf2_ros
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import CameraInfo, RegionOfInterest
from visualization_msgs.msg import Marker, MarkerArray

from transfusion_pose.msg import Keypoints2D, Skeleton3D

SKELETON_TOPIC = "/triangulation/skeleton"
MARKERS_TOPIC = "/triangulation/markers"
GT_TOPIC = "/ground_truth/skeleton"


def load_rig_cameras(path):
    """-> list of camera dicts (name, image_topic, camera_info_topic, frame_id) of a rig file."""
    with open(path) as f:
        rig = yaml.safe_load(f)
    return rig.get("world_frame", "world"), rig["cameras"]


class GraphRecorder:
    def __init__(self, rig_path):
        self.world_frame, self.cameras = load_rig_cameras(rig_path)
        self.lock = threading.Lock()
        self.inputs = {c["name"]: {} for c in self.cameras}      # camera -> {stamp: wall}
        self.keypoints = {c["name"]: [] for c in self.cameras}   # camera -> [(wall, msg)]
        self.skeletons = []                                      # [(wall, msg)]
        self.markers = []                                        # [(wall, msg)]
        self.ground_truth = {}                                   # stamp -> msg
        self.diagnostics = {}                                    # status name -> {key: value}
        self.last_input_wall = None
        self.tf_buffer = tf2_ros.Buffer(cache_time=rospy.Duration(120))
        self.tf_listener = tf2_ros.TransformListener(self.tf_buffer)
        self._subs = []

    def wait_for_graph(self, timeout=90.0, keypoints=True):
        """Blocks until the nodelets advertise their outputs (the model is loaded), then subscribes
        to the inputs, so that the bag (played with wait-for-subscribers) starts after that.
        keypoints=False: only wait for the triangulation nodelet (no pair nodelet running)."""
        wanted = {SKELETON_TOPIC}
        if keypoints:
            wanted |= {f"/{c['name']}/keypoints" for c in self.cameras}
        deadline = time.time() + timeout
        while time.time() < deadline and not rospy.is_shutdown():
            published = {name for name, _ in rospy.get_published_topics()}
            if wanted <= published:
                break
            time.sleep(0.2)
        else:
            raise AssertionError(f"graph not up after {timeout} s: missing "
                                 f"{sorted(wanted - published)}")
        self._subs.append(rospy.Subscriber(SKELETON_TOPIC, Skeleton3D, self._on_skeleton,
                                           queue_size=100))
        self._subs.append(rospy.Subscriber(MARKERS_TOPIC, MarkerArray, self._on_markers,
                                           queue_size=100))
        self._subs.append(rospy.Subscriber("/diagnostics", DiagnosticArray, self._on_diagnostics,
                                           queue_size=100))
        for c in self.cameras:
            name = c["name"]
            self._subs.append(rospy.Subscriber(
                f"/{name}/keypoints", Keypoints2D,
                lambda m, n=name: self._append(self.keypoints[n], m), queue_size=100))
            self._subs.append(rospy.Subscriber(f"/{name}/roi", RegionOfInterest, queue_size=1))
            self._subs.append(rospy.Subscriber(
                c["camera_info_topic"], CameraInfo,
                lambda m, n=name: self._on_input(n, m), queue_size=100))
        self._subs.append(rospy.Subscriber(GT_TOPIC, Skeleton3D, self._on_gt, queue_size=100))

    def _append(self, target, msg):
        with self.lock:
            target.append((time.time(), msg))

    def _on_input(self, name, msg):
        now = time.time()
        with self.lock:
            self.inputs[name].setdefault(msg.header.stamp.to_nsec(), now)
            self.last_input_wall = now

    def _on_skeleton(self, msg):
        self._append(self.skeletons, msg)

    def _on_markers(self, msg):
        self._append(self.markers, msg)

    def _on_gt(self, msg):
        with self.lock:
            self.ground_truth[msg.header.stamp.to_nsec()] = msg

    def _on_diagnostics(self, msg):
        with self.lock:
            for status in msg.status:
                values = {kv.key: kv.value for kv in status.values}
                values["_level"] = status.level
                values["_message"] = status.message
                self.diagnostics[status.name] = values

    def wait_for_end_of_bag(self, first_timeout=60.0, quiet=2.0, settle=2.5, limit=120.0):
        """Waits for the first input, then until no input arrived for `quiet` s, then `settle` s
        more so that the last sets get processed and the diagnostics refresh."""
        start = time.time()
        while self.last_input_wall is None:
            if time.time() - start > first_timeout or rospy.is_shutdown():
                raise AssertionError(f"no input on the camera_info topics after {first_timeout} s")
            time.sleep(0.1)
        while time.time() - self.last_input_wall < quiet and time.time() - start < limit:
            time.sleep(0.1)
        time.sleep(settle)

    def input_stamps(self):
        with self.lock:
            return {n: dict(v) for n, v in self.inputs.items()}

    def all_input_stamps(self):
        stamps = set()
        for per_camera in self.input_stamps().values():
            stamps |= set(per_camera)
        return stamps

    def first_receipt(self, stamp_ns):
        """Wall time the first camera_info of an instant arrived (the input time of that set)."""
        times = [v[stamp_ns] for v in self.input_stamps().values() if stamp_ns in v]
        return min(times) if times else None

    def skeleton_latencies(self):
        """[(stamp_ns, wall latency s)]: skeleton receipt minus first input receipt."""
        out = []
        with self.lock:
            skeletons = list(self.skeletons)
        for wall, msg in skeletons:
            first = self.first_receipt(msg.header.stamp.to_nsec())
            if first is not None:
                out.append((msg.header.stamp.to_nsec(), wall - first))
        return out

    def promised_latency(self):
        """The stamp-to-skeleton latency (s) a latest-only graph promises, read from its own
        diagnostics instead of a wall-clock constant (the tests run on machines of any speed): a
        set waits at most one instant's turns of the pair worker (every pair's processing) in its
        pair's slot, then its own instant's turns (the instant's keypoints go out together), then
        the triangulation's wait for views that did not come. A queue of n sets adds n instants'
        turns. Pairs on other hosts (their own workers) only make it larger."""
        processing = [float(p["processing ms (mean)"]) for k, p in self.pair_diagnostics().items()
                      if "processing ms (mean)" in p]
        wait = float(self.triangulation_diagnostics().get("wait for views ms", 0.0))
        if not processing:
            raise AssertionError("no pair diagnostics with a processing time")
        return (2.0 * sum(processing) + wait) / 1e3

    def pair_diagnostics(self):
        with self.lock:
            return {k: v for k, v in self.diagnostics.items() if ": pair " in k}

    def triangulation_diagnostics(self):
        with self.lock:
            for k, v in self.diagnostics.items():
                if k.endswith(": triangulation"):
                    return v
        return {}


def wait_for_connections(publishers, timeout=30.0):
    """Blocks until each rospy publisher is connected to every subscriber the master lists for its
    topic. rospy connects lazily: a message published before that is lost for the late one."""
    master = rosgraph.Master(rospy.get_name())
    deadline = time.time() + timeout
    while True:
        subscribers = {topic: len(nodes) for topic, nodes in master.getSystemState()[1]}
        pending = [p.resolved_name for p in publishers
                   if p.get_num_connections() < subscribers.get(p.resolved_name, 0)]
        if not pending:
            return
        if time.time() > deadline:
            raise AssertionError(f"publishers not connected to all subscribers after {timeout} s: "
                                 f"{pending}")
        time.sleep(0.1)


def has_root(msg):
    n = list(msg.num_views)
    return len(n) == 17 and (n[0] > 0 or (n[1] > 0 and n[4] > 0))


def is_delete_all(marker):
    return marker.action == Marker.DELETEALL


def keypoints_message(camera, X, stamp, confidence=0.9):
    """Keypoints2D of a rig camera (transfusion_pose.rig RigCamera) seeing the 17 world points X
    (metres) exactly: projected with its distortion, every joint valid."""
    from transfusion_pose.skeleton import JOINTS
    uv = camera.model.project(X)
    k = Keypoints2D()
    k.header.stamp = stamp
    k.header.frame_id = camera.frame_id
    k.camera_name = camera.name
    k.image_width, k.image_height = camera.model.width, camera.model.height
    k.joint_names = list(JOINTS)
    k.x, k.y = uv[:, 0].tolist(), uv[:, 1].tolist()
    k.confidence = [confidence] * len(JOINTS)
    k.valid = [True] * len(JOINTS)
    return k


def truth_and_camera_infos(bag_path, rig):
    """The bag's ground-truth skeletons ([17x3] arrays, in order) and one CameraInfo per camera
    info topic of the rig."""
    import numpy as np
    import rosbag
    truth, infos = [], {}
    with rosbag.Bag(bag_path) as bag:
        for _, msg, _ in bag.read_messages(topics=[GT_TOPIC]):
            truth.append(np.array([[p.x, p.y, p.z] for p in msg.positions]))
        for topic, msg, _ in bag.read_messages(topics=[c.camera_info_topic for c in rig.cameras]):
            infos.setdefault(topic, msg)
    return truth, infos


def bag_input_stamps(bag_path, cameras):
    """camera name -> the set of its camera_info stamps (ns) in the bag: what the graph was given,
    whether or not the recorder's own subscription had connected by then."""
    import rosbag
    by_topic = {c["camera_info_topic"]: c["name"] for c in cameras}
    stamps = {name: set() for name in by_topic.values()}
    with rosbag.Bag(bag_path) as bag:
        for topic, msg, _ in bag.read_messages(topics=list(by_topic)):
            stamps[by_topic[topic]].add(msg.header.stamp.to_nsec())
    return stamps


def keypoint_inputs(rig, recorder, infos, queue_size=10):
    """For a triangulation nodelet running alone: waits for it, publishes (latched) every
    camera's CameraInfo, and returns {camera: Keypoints2D publisher}, all connected."""
    pubs = {c.name: rospy.Publisher(f"/{c.name}/keypoints", Keypoints2D, queue_size=queue_size)
            for c in rig.cameras}
    info_pubs = {c.name: rospy.Publisher(c.camera_info_topic, CameraInfo, queue_size=10,
                                         latch=True) for c in rig.cameras}
    recorder.wait_for_graph(keypoints=False)
    # A message sent before the nodelet's subscription to a camera is up would miss a view.
    wait_for_connections(list(pubs.values()) + list(info_pubs.values()))
    for c in rig.cameras:
        info_pubs[c.name].publish(infos[c.camera_info_topic])
    time.sleep(1.0)
    return pubs



def triangulation_test_inputs(queue_size=10):
    """For a rostest of the triangulation nodelet alone (~rig, ~bag): (rig, recorder, the bag's
    ground-truth skeletons, {camera: Keypoints2D publisher}), every input connected."""
    from transfusion_pose.rig import load_rig
    rig_path = rospy.get_param("~rig")
    rig = load_rig(rig_path)
    recorder = GraphRecorder(rig_path)
    truth, infos = truth_and_camera_infos(rospy.get_param("~bag"), rig)
    return rig, recorder, truth, keypoint_inputs(rig, recorder, infos, queue_size)


def camera_publishers(cameras, queue_size=2):
    """{(kind, camera name): rospy.Publisher} for each camera dict of a rig file: "image" (raw on
    image_topic), "jpeg" (sensor_msgs/CompressedImage on <image_topic>/compressed) and "info"."""
    from sensor_msgs.msg import CameraInfo, CompressedImage, Image
    pubs = {}
    for c in cameras:
        n = c["name"]
        pubs[("image", n)] = rospy.Publisher(c["image_topic"], Image, queue_size=queue_size)
        pubs[("jpeg", n)] = rospy.Publisher(c["image_topic"] + "/compressed", CompressedImage,
                                            queue_size=queue_size)
        pubs[("info", n)] = rospy.Publisher(c["camera_info_topic"], CameraInfo,
                                            queue_size=queue_size)
    return pubs
