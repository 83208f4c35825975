"""The bench's own bookkeeping (its figures are timings, measured by scripts/bench.py, never here)."""
import sys

import pytest
import torch

from graph_run import ROOT

sys.path.insert(0, str(ROOT / "scripts"))
import bench  # noqa: E402


def test_one_thread_figures_give_torch_its_threads_back():
    """The F-hat and PPO figures run on one thread; EEGNet's training, measured after them in
    the same process, must get the machine's threads again (it once trained on one)."""
    threads = torch.get_num_threads()
    measured_on = bench.one_torch_thread(torch.get_num_threads)()
    assert measured_on == 1 and torch.get_num_threads() == threads
    with pytest.raises(ZeroDivisionError):
        bench.one_torch_thread(lambda: 1 / 0)()
    assert torch.get_num_threads() == threads  # also when a figure fails
