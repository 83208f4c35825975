from glob import glob

from setuptools import find_packages, setup

package_name = "bci_learning"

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
    description="Arbiter (active query gating), actor, learners, evaluator and the MCAP recorder.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "arbiter = bci_learning.arbiter_node:main",
            "actor = bci_learning.actor_node:main",
            "recorder = bci_learning.recorder_node:main",
            "hf_learner = bci_learning.hf_learner_node:main",
            "evaluator = bci_learning.evaluator_node:main",
            "ppo_learner = bci_learning.ppo_learner_node:main",
            "rl_actor = bci_learning.rl_actor_node:main",
        ],
    },
)
