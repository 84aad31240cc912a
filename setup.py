"""ament_python build of hydroarm: `colcon build` puts executables in lib/hydroarm (setup.cfg)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "hydroarm"

# Every executable `ros2 run hydroarm <name>` finds; the same names land in the venv's bin/ when
# the package is pip-installed, so the nodes also run without the ROS command line.
EXECUTABLES = {
    "target_generator": "hydroarm_control.nodes.target_generator:main",
    "planner": "hydroarm_control.nodes.planner:main",
    "flow_optimizer": "hydroarm_control.nodes.flow_optimizer:main",
    "valve_controller": "hydroarm_control.nodes.valve_controller:main",
    "control_chain": "hydroarm_control.nodes.control_chain:main",
    "sim_plant": "hydroarm_control.nodes.sim_plant:main",
    "bag_recorder": "hydroarm_control.nodes.bag_recorder:main",
    "hardware_bridge": "hydroarm_control.nodes.hardware_bridge:main",
    "fake_target": "hydroarm_sim.fake_target_main:main",
    "hydroarm-bag": "hydroarm_control.bags.cli:main",
    "hydroarm-experiments": "hydroarm_control.experiments.cli:main",
    "hydroarm-circle": "hydroarm_control.kinematic_loop:main",
    "hydroarm-urdf": "hydroarm_control.model.urdf:main",
    "hydroarm-optimum": "hydroarm_control.optimum.cli:main",
    "hydroarm-stability": "hydroarm_control.experiments.stability:main",
    "hydroarm-launch": "hydroarm_control.launcher.cli:main",
}

# Runtime Python dependencies by pip distribution name (test/test_package_metadata.py checks
# them against requirements.txt and package.xml).
INSTALL_REQUIRES = [
    "setuptools", "numpy", "pyyaml", "scipy", "daqp", "qpsolvers", "numba", "pin", "rosbags",
    "mcap", "matplotlib", "casadi", "piqp",
]
EXTRAS_REQUIRE = {
    # ROS 2 Jazzy from PyPI wheels, for an environment without a ROS install.
    "ros": ["ros-jazzy-rclpy[fastrtps]", "ros-jazzy-common-interfaces"],
    # Tests and the colcon overlay of `make setup`.
    "test": ["pytest", "pytest-rerunfailures", "colcon-common-extensions", "wheel"],
    # `make lint`: ruff and mypy (with the PyYAML stubs).
    "lint": ["ruff", "mypy", "types-PyYAML"],
}

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=["hydroarm_base*", "hydroarm_control*", "hydroarm_link*",
                                     "hydroarm_sim*", "hydroarm_msgs_py*"]),
    package_data={"": ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.xml")),
        (f"share/{PACKAGE}/config/experiments", glob("config/experiments/*.yaml")),
        (f"share/{PACKAGE}/config/experiments/suites", glob("config/experiments/suites/*.yaml")),
        (f"share/{PACKAGE}/config/urdf", glob("config/urdf/*.urdf")),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.xml")),
    ],
    # The runtime set (pins in requirements.txt). ROS itself (rclpy, the message packages) comes
    # from the ROS install, or from PyPI wheels with `pip install .[ros]`; test tools: `.[test]`.
    install_requires=INSTALL_REQUIRES,
    extras_require=EXTRAS_REQUIRE,
    zip_safe=True,
    maintainer="hydroarm developers",
    maintainer_email="hydroarm@example.com",
    description="Anti-saturation flow optimisation for a redundant hydraulic manipulator (ROS 2).",
    license="Apache-2.0",
    entry_points={"console_scripts": [f"{name} = {target}"
                                      for name, target in EXECUTABLES.items()]},
)
