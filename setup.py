"""ament_python package nfs_ros."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "nfs_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=[PACKAGE, f"{PACKAGE}.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
        (f"share/{PACKAGE}/urdf", glob("urdf/*")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="nfs_ros maintainers",
    maintainer_email="nfs-ros-maintainers@users.noreply.github.com",
    description="North finding with a fiber-optic gyro on a turntable.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            f"gyro_driver = {PACKAGE}.nodes.gyro_driver:main",
            f"inclinometer_driver = {PACKAGE}.nodes.inclinometer_driver:main",
            f"turntable = {PACKAGE}.nodes.turntable:main",
            f"orchestrator = {PACKAGE}.nodes.orchestrator:main",
            # the tools, as `./nfs NAME` runs them: `ros2 run nfs_ros replay BAG --json`
            f"bringup = {PACKAGE}.cli.main:bringup",
            f"replay = {PACKAGE}.cli.main:replay",
            f"allan = {PACKAGE}.cli.main:allan",
            f"find_north = {PACKAGE}.cli.main:find_north",
            f"play = {PACKAGE}.cli.main:play",
        ],
    },
)
