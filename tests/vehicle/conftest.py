import pytest

from vehicle.loader import Loader


@pytest.fixture
def flat_loader():
    L = Loader(world="flat", start_pose=[0.0, 0.0, 0.0])
    yield L
    L.close()


def settle(L, steps=64):
    for _ in range(steps):
        L.step_physics()
