from setuptools import find_packages, setup

PACKAGE = "plant_sim"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="Planer developers",
    maintainer_email="planer-dev@example.com",
    description="Simulated planing machine: spindle plant, feed table, ECAT surface simulator and replay driver.",
    license="Apache-2.0",
    entry_points={"console_scripts": [
        "planer-surface = plant_sim.surface_cli:main",
        "spindle_plant = plant_sim.spindle_plant_node:main",
        "zero_controller = plant_sim.zero_controller_node:main",
        "replay = plant_sim.replay_node:main",
        "planer-record-csv = plant_sim.record_log:main",
    ]},
)
