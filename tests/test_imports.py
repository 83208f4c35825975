"""What each kind of module may import: the cores no rclpy (functional core, imperative shell),
the acting nodes no torch (they run in numpy on the learners' weights; torch would cost
every actor process seconds to start and about 200 MB), and the launcher's check of a run's
configuration neither torch nor MNE (seconds before any node could start). And what each
package imports, its package.xml declares."""
import ast
import os
import re
import subprocess
import sys
from xml.etree import ElementTree

import pytest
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


# rosdep keys of the libraries the packages import (ros/rosdistro, rosdep/python.yaml), and the
# pip names of those it has no key for: requirements.txt installs them, package.xml says so
ROSDEP_KEYS = {"numpy": "python3-numpy", "yaml": "python3-yaml", "PIL": "python3-pil", "torch": "python3-torch",
               "scipy": "python3-scipy", "sklearn": "python3-sklearn", "pybullet": "python3-pybullet-pip",
               "pybullet_data": "python3-pybullet-pip", "pybullet_utils": "python3-pybullet-pip",
               "gymnasium": "python3-gymnasium-pip", "pytest": "python3-pytest"}
PIP_ONLY = {"mne": "mne", "edfio": "edfio", "pyriemann": "pyriemann", "pylsl": "pylsl", "pyxdf": "pyxdf",
            "mcap": "mcap", "mcap_ros2": "mcap-ros2-support", "foxglove": "foxglove-sdk"}


@pytest.mark.parametrize("package", ["bci_sim", "bci_learning", "bci_eeg"])
def test_each_package_xml_declares_what_its_package_imports_and_only_keys_rosdep_knows(package):
    """`rosdep install --from-paths ros2_ws/src` reads package.xml: an import without its key is
    missing on a system install, and a key rosdep does not know (python3-mne, once) stops it."""
    from ament_index_python.packages import get_packages_with_prefixes
    src = ROOT / "ros2_ws" / "src" / package
    with_comments = ElementTree.XMLParser(target=ElementTree.TreeBuilder(insert_comments=True))
    xml = ElementTree.parse(src / "package.xml", with_comments).getroot()
    declared = {e.text for e in xml if e.tag in ("depend", "exec_depend")}
    imported = set()
    for path in (src / package).glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                imported |= {alias.name.split(".")[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                imported.add(node.module.split(".")[0])
    imported -= set(sys.stdlib_module_names) | {package}
    ros = set(get_packages_with_prefixes())
    unknown = sorted(m for m in imported if m not in ros and m not in ROSDEP_KEYS and m not in PIP_ONLY)
    assert not unknown, f"imported by {package}, with no rosdep key or pip name here: {unknown}"
    keys = {m if m in ros else ROSDEP_KEYS[m] for m in imported if m not in PIP_ONLY}
    assert keys <= declared, f"{package}/package.xml lacks {sorted(keys - declared)}"
    every_key = {e.text for e in xml if isinstance(e.tag, str) and e.tag.endswith("depend")}
    not_keys = every_key - ros - set(ROSDEP_KEYS.values())
    assert not not_keys, f"{package}/package.xml names what rosdep has no key for: {sorted(not_keys)}"
    requirements = (ROOT / "requirements.txt").read_text()
    for module in imported & set(PIP_ONLY):
        assert re.search(rf"^{re.escape(PIP_ONLY[module])}==", requirements, re.M), module
        assert PIP_ONLY[module] in "".join(c.text for c in xml.iter(ElementTree.Comment)), module
