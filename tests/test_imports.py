"""What each kind of module may import: the cores no rclpy (functional core, imperative shell),
the acting nodes no torch (they run in numpy on the learners' weights; torch would cost
every actor process seconds to start and about 200 MB), and the launcher's check of a run's
configuration neither torch nor MNE (seconds before any node could start)."""
import os
import subprocess
import sys

from graph_run import ROOT

ACTING_NODES = ["bci_learning.actor_node", "bci_learning.rl_actor_node", "bci_learning.evaluator_node"]
CORES = ["bci_learning.driver", "bci_learning.ppo", "bci_learning.hf_learning", "bci_learning.gating",
         "bci_learning.akinola2019", "bci_learning.trained", "bci_sim.tasks", "bci_eeg.online", "bci_eeg.oracle"]


def imported_packages(modules: list) -> set:
    """Top-level packages loaded after importing `modules` in a fresh interpreter."""
    return loaded_after(f"for m in {modules!r}: importlib.import_module(m)")


def loaded_after(code: str) -> set:
    """Top-level packages loaded after running `code` in a fresh interpreter."""
    code = f"import importlib, sys\n{code}\nprint(' '.join(sorted({{m.split('.')[0] for m in sys.modules}})))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, "BCI_ENV": "1"})
    return set(out.stdout.split())


def test_the_acting_nodes_do_not_import_torch():
    loaded = imported_packages(ACTING_NODES)
    assert "rclpy" in loaded and "torch" not in loaded


def test_the_cores_do_not_import_rclpy():
    loaded = imported_packages(CORES)
    assert "torch" in loaded and "rclpy" not in loaded


def test_the_launcher_checks_an_eeg_run_without_torch_or_mne():
    loaded = loaded_after(f"sys.path.insert(0, {str(ROOT / 'scripts')!r})\nimport launch\n"
                          "launch.resolve_config(launch.parse_args(['--feedback', 'eeg', '--eeg-model', "
                          f"{__file__!r}, '--labels', '10']))")
    assert "yaml" in loaded and not loaded & {"torch", "mne", "scipy"}
