"""What each kind of module may import: the cores no rclpy (functional core, imperative shell),
and the acting nodes no torch (they run in numpy on the learners' weights; torch would cost
every actor process seconds to start and about 200 MB)."""
import subprocess
import sys

ACTING_NODES = ["bci_learning.actor_node", "bci_learning.rl_actor_node", "bci_learning.evaluator_node"]
CORES = ["bci_learning.driver", "bci_learning.ppo", "bci_learning.hf_learning", "bci_learning.gating",
         "bci_learning.akinola2019", "bci_sim.tasks", "bci_eeg.online", "bci_eeg.oracle"]


def imported_packages(modules: list) -> set:
    """Top-level packages loaded after importing `modules` in a fresh interpreter."""
    code = (f"import importlib, sys\nfor m in {modules!r}: importlib.import_module(m)\n"
            "print(' '.join(sorted({m.split('.')[0] for m in sys.modules})))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return set(out.stdout.split())


def test_the_acting_nodes_do_not_import_torch():
    loaded = imported_packages(ACTING_NODES)
    assert "rclpy" in loaded and "torch" not in loaded


def test_the_cores_do_not_import_rclpy():
    loaded = imported_packages(CORES)
    assert "torch" in loaded and "rclpy" not in loaded
