from glob import glob

from setuptools import find_packages, setup

package_name = "bci_sim"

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
    description="pybullet reaching arm, task grids, shortest paths and the sim node.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "sim = bci_sim.sim_node:main",
            "camera = bci_sim.camera_node:main",
        ],
    },
)
