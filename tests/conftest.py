import pathlib
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))


@pytest.fixture(scope="session")
def reaching_env():
    from bci_sim.reaching import ReachingEnv
    env = ReachingEnv(seed=0)
    yield env
    env.close()
