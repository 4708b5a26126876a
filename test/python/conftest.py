"""Shared pytest fixtures of the Python tests."""
import pytest

from transfusion_pose.evaluate import PIPELINE_CANDIDATES, find_binary


def _built(name):
    """A built C++ tool (the tests that run it skip, saying why, without a build)."""
    try:
        return find_binary(None, [c.replace("offline_pipeline", name) for c in PIPELINE_CANDIDATES],
                           name)
    except ValueError as exc:
        pytest.skip(str(exc))


@pytest.fixture(scope="session")
def offline_pipeline():
    return _built("offline_pipeline")


@pytest.fixture(scope="session")
def triangulate_poses():
    return _built("triangulate_poses")
