from setuptools import find_packages, setup

PACKAGE = "defect_analysis"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={PACKAGE: ["models/*.json"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="Planer developers",
    maintainer_email="planer-dev@example.com",
    description="Vibration-defect diagnosis of planed surfaces: Gaussian filter, EMD, PCA, competitive network.",
    license="Apache-2.0",
    entry_points={"console_scripts": [
        "planer-diagnose = defect_analysis.diagnose_cli:main",
        "defect_classifier = defect_analysis.classifier_node:main",
    ]},
)
