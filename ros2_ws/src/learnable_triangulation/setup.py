from glob import glob

from setuptools import find_packages, setup

package_name = "learnable_triangulation"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/launch", glob("launch/*.py")),
        ("share/" + package_name + "/rviz", glob("rviz/*.rviz")),
        # The node's defaults live with the project's other YAML in the repository's config/.
        (
            "share/" + package_name + "/config",
            ["../../../config/triangulation_node.yaml", "../../../config/fastdds_profile.xml"],
        ),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="Learnable triangulation maintainers",
    maintainer_email="maintainers@learnable-triangulation.invalid",
    description="Multi-camera 3D human pose (learnable triangulation) for ROS 2",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "triangulation_node = learnable_triangulation.node:main",
            "lt-bag = learnable_triangulation.tools.bag_tools:main",
            "lt-demo = learnable_triangulation.tools.demo:main",
            # The core CLI, reachable as `ros2 run learnable_triangulation lt-calibrate`.
            "lt-calibrate = lt_core.tools.calibrate:main",
        ],
    },
)
