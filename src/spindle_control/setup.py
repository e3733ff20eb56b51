from setuptools import find_packages, setup

PACKAGE = "spindle_control"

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
    description="Encoder-synchronised LQG run-out compensation and vibration cancellation controller.",
    license="Apache-2.0",
    entry_points={"console_scripts": [
        "lqg_controller = spindle_control.lqg_controller_node:main",
        "runout_reference = spindle_control.runout_reference_node:main",
    ]},
)
