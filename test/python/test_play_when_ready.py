"""scripts/play_when_ready.py's wait for the graph: ready, timeout and shutdown are told apart (a
launch stopped while the model loads is not reported as a graph that never came up)."""
import importlib.util
import os

import pytest

REPO = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))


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


def test_bad_parameters_name_the_parameter_and_file(pwr, tmp_path):
    bag = tmp_path / "x.bag"
    bag.write_bytes(b"")
    rig = tmp_path / "rig.yaml"
    rig.write_text("cameras:\n  - {name: cam1, image_topic: /cam1/image_raw, "
                   "camera_info_topic: /cam1/camera_info}\n"
                   "  - {name: cam2, image_topic: /cam2/image_raw, "
                   "camera_info_topic: /cam2/camera_info}\npairs: [[cam1, cam2]]\n")
    assert pwr.input_error(str(bag), str(rig), 120.0) is None
    assert pwr.input_error("", str(rig), 120.0) == "~bag and ~rig are required"
    assert pwr.input_error(str(tmp_path / "no.bag"), str(rig), 120.0).startswith(
        "~bag: no such file: ")
    error = pwr.input_error(str(bag), str(tmp_path / "no.yaml"), 120.0)
    assert error.startswith("~rig: cannot read the rig file ") and "no.yaml" in error
    unpaired = tmp_path / "unpaired.yaml"
    unpaired.write_text("cameras: []\npairs: []\n")
    assert "has no camera in a pair" in pwr.input_error(str(bag), str(unpaired), 120.0)
    assert pwr.input_error(str(bag), str(rig), "soon").startswith("~timeout: ")
    assert pwr.input_error(str(bag), str(rig), 0).startswith("~timeout: ")
    assert pwr.input_error(str(bag), str(rig), 120.0, "--loop -r 0.5") is None
    assert pwr.input_error(str(bag), str(rig), 120.0, "-r '0.5").startswith("~play_args: ")
