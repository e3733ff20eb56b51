from glob import glob

from setuptools import find_packages, setup

PACKAGE = "planer_bringup"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/security", ["security/planer_policy.xml"]),
        ("share/" + PACKAGE + "/config", sorted(glob("config/*.yaml"))),
        ("share/" + PACKAGE + "/launch", sorted(glob("launch/*.launch.py"))),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="Planer developers",
    maintainer_email="planer-dev@example.com",
    description="How the whole planing machine is assembled: scenarios, graph runner, planer-machine, demo.",
    license="Apache-2.0",
    entry_points={"console_scripts": [
        "planer-machine = planer_bringup.machine_cli:main",
        "planer-demo = planer_bringup.demo:main",
        "machine_frames = planer_bringup.machine_frames_node:main",
    ]},
)
