import numpy as np
import pytest

from ompl import util as ou

from ompl_handnet.groundtruth import GroundTruth
from ompl_handnet.hand import Hand


ou.RNG.setSeed(1)  # OMPL's sampling is seeded once per process


@pytest.fixture(scope="session")
def hand() -> Hand:
    return Hand.load("allegro_left")


@pytest.fixture(scope="session")
def right_hand() -> Hand:
    return Hand.load("allegro_right")


@pytest.fixture(scope="session")
def gt(hand) -> GroundTruth:
    """Single-process ground truth (workers=0) for the left hand."""
    g = GroundTruth(hand, workers=0)
    yield g
    g.close()


@pytest.fixture
def run_cli(capsys):
    """``run_cli(*argv)``: ``ompl-handnet ARGV`` in this process (no interpreter start-up) ->
    (exit status, stderr)."""
    from ompl_handnet import cli

    def run(*argv) -> tuple[int, str]:
        try:
            rc = cli.main([str(a) for a in argv])
        except SystemExit as e:  # argparse
            rc = e.code
        return rc, capsys.readouterr().err

    return run


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def points_near_hand(rng, n: int) -> np.ndarray:
    """Points in a box around the hand (base frame, m): many near or inside the fingers."""
    return rng.uniform([-0.04, -0.09, -0.1], [0.12, 0.09, 0.24], size=(n, 3))
