import os
from glob import glob

from setuptools import find_packages, setup

package_name = "flexarm"


def _files(pattern):
    return sorted(f for f in glob(pattern) if os.path.isfile(f))


setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(include=["flexarm_planner", "flexarm_planner.*",
                                    "flexarm_sim", "flexarm_sim.*"],
                           exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", _files("config/*.yaml")),
        ("share/" + package_name + "/launch", _files("launch/*.py")),
        ("share/" + package_name + "/models", _files("models/*")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="flexarm maintainers",
    maintainer_email="flexarm@example.com",
    description="Vibration-suppressing trajectory planning for flexible-link arms over ROS 2",
    license="Apache-2.0",
    python_requires=">=3.10",
    entry_points={
        "console_scripts": [
            "flexarm = flexarm_planner.cli:main",
            "flexarm_planner_node = flexarm_planner.ros.planner_node:main",
            "flexarm_sim_node = flexarm_sim.node:main",
        ],
        # `flexarm sim`: the simulator package provides its subcommand (flexarm_planner.cli)
        "flexarm.subcommands": [
            "sim = flexarm_sim.cli",
        ],
    },
)
