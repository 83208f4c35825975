import graph_run
import pytest


@pytest.fixture(autouse=True)
def no_launch_outlives_its_test():
    """A test that fails while its launch runs (or waits on it in vain) leaves no graph behind to
    load the next tests, and its report shows where the launch was."""
    yield
    for report in graph_run.stop_leftovers():
        print(report)


@pytest.fixture(scope="session")
def reaching_env():
    from bci_sim.reaching import ReachingEnv
    env = ReachingEnv(seed=0)
    yield env
    env.close()
