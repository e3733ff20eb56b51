from setuptools import find_packages, setup

PACKAGE = "planer_tools"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={PACKAGE: ["data/*.json"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="Planer developers",
    maintainer_email="planer-dev@example.com",
    description="Monitoring without the ros2 CLI: planer-echo and planer-topics.",
    license="Apache-2.0",
    entry_points={"console_scripts": ["planer-echo = planer_tools.echo:main",
                                     "planer-topics = planer_tools.topics:main",
                                     "planer-identify = planer_tools.service_tools:identify_main",
                                     "planer-param = planer_tools.service_tools:param_main",
                                     "planer-diagnostics = planer_tools.diagnostics_cli:main",
                                     "planer-lifecycle = planer_tools.lifecycle_cli:main",
                                     "planer-record = planer_tools.record_cli:main",
                                     "planer-bridge = planer_tools.bridge_cli:main"]},
)
