import pytest


@pytest.fixture(scope="session")
def reaching_env():
    from bci_sim.reaching import ReachingEnv
    env = ReachingEnv(seed=0)
    yield env
    env.close()
