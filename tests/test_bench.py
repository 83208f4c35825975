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


def test_an_option_that_measures_nothing_is_refused_before_any_figure(monkeypatch, capsys):
    """A bench run takes half an hour and overwrites docs/BENCHMARKS.md: a count or a duration
    of 0 or less is a usage error at once."""
    monkeypatch.setattr(sys, "argv", ["bench.py", "--stream-s", "-1", "--rl-steps", "0"])
    with pytest.raises(SystemExit) as stop:
        bench.main()
    assert stop.value.code == 2 and "--rl-steps 0, --stream-s -1: must be > 0" in capsys.readouterr().err
