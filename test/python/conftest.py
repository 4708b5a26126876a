"""Shared pytest fixtures of the Python tests."""
import pytest

from transfusion_pose.evaluate import PIPELINE_CANDIDATES, find_binary


@pytest.fixture(scope="session")
def offline_pipeline():
    """The built C++ offline_pipeline (the tests that run it skip, saying why, without a build)."""
    try:
        return find_binary(None, PIPELINE_CANDIDATES, "offline_pipeline")
    except ValueError as exc:
        pytest.skip(str(exc))
