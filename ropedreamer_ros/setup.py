"""ament_python package: ``ros2 run ropedreamer_ros <executable>``.

The nodes sim, predictor, recorder and planner, and the tools bench, demo, demo_plan and perception_eval.
"""

from glob import glob

from setuptools import setup

PACKAGE = "ropedreamer_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=[PACKAGE],
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.rviz")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="RopeDreamer developers",
    maintainer_email="ropedreamer@example.org",
    description="ROS 2 nodes for RopeDreamer: rope simulator, forecaster, MPC planner and MCAP recorder.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            f"sim = {PACKAGE}.sim_node:main",
            f"predictor = {PACKAGE}.predictor_node:main",
            f"recorder = {PACKAGE}.recorder_node:main",
            f"planner = {PACKAGE}.planner_node:main",
            f"bench = {PACKAGE}.bench:main",
            f"demo = {PACKAGE}.demo:main",
            f"demo_plan = {PACKAGE}.demo_plan:main",
            f"perception_eval = {PACKAGE}.perception_eval:main",
        ],
    },
)
