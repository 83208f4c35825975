from glob import glob

from setuptools import find_packages, setup

package_name = "bci_eeg"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="Active Brain-Guided RL team",
    maintainer_email="bci@example.org",
    description="Feedback sources for the graph: the simulated noisy oracle, and the EEG path (simulated amplifier or file replay, MNE preprocessing, EEGNet ErrP decoder).",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "oracle = bci_eeg.oracle_node:main",
            "eeg_source = bci_eeg.eeg_source_node:main",
            "eeg_decoder = bci_eeg.eeg_decoder_node:main",
        ],
    },
)
