import os
import uuid

import graph_run
import pytest


@pytest.fixture(autouse=True, scope="session")
def lsl_of_our_own(tmp_path_factory):
    """The tests' LSL streams in a session of their own (liblsl's SessionID, read from LSLAPICFG by
    every process they start): a lab's amplifiers on the network stay out of the tests, and the
    tests' streams out of the lab's recordings."""
    cfg = tmp_path_factory.mktemp("lsl") / "lsl_api.cfg"
    cfg.write_text(f"[lab]\nSessionID = bci-tests-{uuid.uuid4().hex}\n\n[log]\nlevel = -1\n")
    os.environ["LSLAPICFG"] = str(cfg)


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
