from setuptools import find_packages, setup

PACKAGE = "vision_ps"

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
    description="Dynamic photometric stereo: camera simulation, reconstruction and cuttermark measurement.",
    license="Apache-2.0",
    entry_points={"console_scripts": [
        "planer-ps = vision_ps.ps_cli:main",
        "planer-flat = vision_ps.flat_field:main",
        "planer-ps-study = vision_ps.speed_study:main",
        "dps_camera = vision_ps.camera_node:main",
        "dps_pipeline = vision_ps.pipeline_node:main",
        "runout_corrector = vision_ps.runout_corrector_node:main",
    ]},
)
