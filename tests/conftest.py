import numpy as np
import pytest

from dasph.config import build_scene


def make_scene(**groups):
    """A validated scene from {group: {key: value}} dictionaries (keys as in the namelist)."""
    return build_scene(groups)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
