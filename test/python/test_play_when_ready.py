"""scripts/play_when_ready.py: the rig read as the nodelets read it, the topics of the paired
cameras, the wait for the graph (ready, timeout and shutdown told apart: a launch stopped while
the model loads is not reported as a graph that never came up), and the paused player's wait
until the graph is connected to every input."""
import importlib.util
import os

import pytest
import yaml

REPO = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))
RIGS = os.path.join(REPO, "test", "data", "rigs")


@pytest.fixture(scope="module")
def pwr():
    pytest.importorskip("rospy")
    spec = importlib.util.spec_from_file_location(
        "play_when_ready", os.path.join(REPO, "scripts", "play_when_ready.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class FakeMaster:
    """getSystemState() answers from a list of states, the last one repeated."""

    def __init__(self, states):
        self.states, self.calls = states, 0

    def getSystemState(self):
        state = self.states[min(self.calls, len(self.states) - 1)]
        self.calls += 1
        return state


OUTPUTS = ["/cam1/keypoints", "/triangulation/skeleton"]
INPUTS = ["/cam1/image_raw"]
NOTHING = ([], [], [])
UP = ([("/cam1/keypoints", ["/m"]), ("/triangulation/skeleton", ["/m"])],
      [("/cam1/image_raw", ["/m"]), ("/cam1/camera_info", ["/m"])], [])


def test_ready_once_every_topic_is_there(pwr):
    master = FakeMaster([NOTHING, NOTHING, UP])
    status, missing = pwr.wait_for_graph(OUTPUTS, INPUTS, 5.0, master=master,
                                         stopped=lambda: False, period=0.0)
    assert (status, missing, master.calls) == ("ready", [], 3)


def test_timeout_names_what_is_missing(pwr):
    half = ([("/cam1/keypoints", ["/m"])], [], [])
    status, missing = pwr.wait_for_graph(OUTPUTS, INPUTS, 0.05, master=FakeMaster([half]),
                                         stopped=lambda: False, period=0.01)
    assert status == "timeout"
    assert missing == ["/triangulation/skeleton", "/cam1/image_raw"]


def test_shutdown_is_not_a_timeout(pwr):
    polls = iter([False, False, True])
    status, _ = pwr.wait_for_graph(OUTPUTS, INPUTS, 5.0, master=FakeMaster([NOTHING]),
                                   stopped=lambda: next(polls), period=0.0)
    assert status == "shutdown"


def test_waits_for_the_named_node_on_every_topic(pwr):
    # The recorder /rec subscribes to cam1's camera_info only on the second poll.
    late = (UP[0], UP[1][:1] + [("/cam1/camera_info", ["/m", "/rec"])], [])
    master = FakeMaster([UP, late])
    status, _ = pwr.wait_for_graph(OUTPUTS, INPUTS, 5.0, node="/rec",
                                   node_topics=["/cam1/camera_info"], master=master,
                                   stopped=lambda: False, period=0.0)
    assert (status, master.calls) == ("ready", 2)


def test_plays_once_the_graph_is_connected_to_every_input(pwr):
    # The player /play_1 publishes both topics; the recorder /rec connects at once, the pair
    # nodelet /m to the image first and to the camera_info a poll later.
    state = ([("/cam1/image_raw", ["/play_1"]), ("/cam1/camera_info", ["/play_1"])], [], [])
    links = iter([
        [[1, "/rec", "o", "TCPROS", "/cam1/camera_info", True]],
        [[1, "/rec", "o", "TCPROS", "/cam1/camera_info", True],
         [2, "/m", "o", "TCPROS", "/cam1/image_raw", True],
         [3, "/m", "o", "TCPROS", "/cam1/camera_info", False]],  # not connected yet
        [[1, "/rec", "o", "TCPROS", "/cam1/camera_info", True],
         [2, "/m", "o", "TCPROS", "/cam1/image_raw", True],
         [3, "/m", "o", "TCPROS", "/cam1/camera_info", True]],
    ])
    calls = []

    def bus_info(node):
        calls.append(node)
        return next(links)

    status, missing = pwr.wait_for_connections(
        ["/cam1/image_raw", "/cam1/camera_info"], 5.0, exclude={"/rec"},
        master=FakeMaster([state]), bus_info=bus_info, stopped=lambda: False, period=0.0)
    assert (status, missing, calls) == ("ready", [], ["/play_1"] * 3)
    only_rec = iter([[[1, "/rec", "o", "TCPROS", "/cam1/camera_info", True]]] * 1000)
    status, missing = pwr.wait_for_connections(
        ["/cam1/image_raw", "/cam1/camera_info"], 0.05, exclude={"/rec"},
        master=FakeMaster([state]), bus_info=lambda node: next(only_rec), stopped=lambda: False,
        period=0.01)
    assert (status, missing) == ("timeout", ["/cam1/image_raw", "/cam1/camera_info"])
    # to=: that node's link only (the recorder on the skeleton, not the graph's own links)
    outputs = ([("/triangulation/skeleton", ["/manager"])], [], [])
    graph_only = [[1, "/rviz", "o", "TCPROS", "/triangulation/skeleton", True]]
    assert pwr.wait_for_connections(["/triangulation/skeleton"], 0.05, to="/rec",
                                    master=FakeMaster([outputs]), bus_info=lambda n: graph_only,
                                    stopped=lambda: False, period=0.01)[0] == "timeout"
    assert pwr.wait_for_connections(["/triangulation/skeleton"], 1.0, to="/rviz",
                                    master=FakeMaster([outputs]), bus_info=lambda n: graph_only,
                                    stopped=lambda: False, period=0.0) == ("ready", [])


def test_the_player_is_the_new_publisher(pwr):
    before = ([("/cam1/image_raw", ["/camera_driver"])], [], [])
    after = ([("/cam1/image_raw", ["/camera_driver", "/play_1798"])], [], [])
    assert pwr.player_node(["/cam1/image_raw"], {"/camera_driver"},
                           master=FakeMaster([before, after]), period=0.0) == "/play_1798"
    assert pwr.player_node(["/cam1/image_raw"], {"/camera_driver"},
                           master=FakeMaster([before]), timeout=0.05, period=0.01) is None


def test_topics_are_those_of_the_paired_cameras(pwr):
    rig = pwr.load_rig(os.path.join(RIGS, "valid_two_cameras.yaml"))
    assert pwr.rig_topics(rig) == (["/left/keypoints", "/right/keypoints"],
                                   ["/left/image_raw", "/right/image_raw"],
                                   ["/left/camera_info", "/right/camera_info"])


def test_bad_parameters_name_the_parameter_and_file(pwr, tmp_path):
    bag = tmp_path / "x.bag"
    bag.write_bytes(b"")
    rig = os.path.join(RIGS, "valid_two_cameras.yaml")

    def error(*args):
        return pwr.read_inputs(*args)[0]

    assert error(str(bag), rig, 120.0) is None
    assert pwr.read_inputs(str(bag), rig, 120.0)[1].names() == ["left", "right"]
    assert error("", rig, 120.0) == "~bag and ~rig are required"
    assert error(str(tmp_path / "no.bag"), rig, 120.0).startswith("~bag: no such file: ")
    missing = error(str(bag), str(tmp_path / "no.yaml"), 120.0)
    assert missing.startswith("~rig: ") and "no.yaml" in missing and "cannot read" in missing
    # A rig the nodelets would refuse is refused here, with load_rig's message (file and key),
    # not waited for until the timeout.
    duplicate = error(str(bag), os.path.join(RIGS, "duplicate_pair.yaml"), 120.0)
    assert duplicate.startswith("~rig: ") and "duplicate_pair.yaml" in duplicate
    assert "'pairs'" in duplicate
    with open(rig) as f:
        data = yaml.safe_load(f)
    data["cameras"], data["pairs"] = data["cameras"][:1], []  # the inline-intrinsics camera alone
    unpaired = tmp_path / "unpaired.yaml"
    unpaired.write_text(yaml.safe_dump(data))
    assert "has no camera in a pair" in error(str(bag), str(unpaired), 120.0)
    assert error(str(bag), rig, "soon").startswith("~timeout: ")
    assert error(str(bag), rig, 0).startswith("~timeout: ")
    assert error(str(bag), rig, 120.0, "--loop -r 0.5") is None
    assert error(str(bag), rig, 120.0, "-r '0.5").startswith("~play_args: ")
