from setuptools import setup

package = "hopper_control"
setup(
    name=package,
    version="0.1.0",
    packages=[package],
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{package}"]),
        (f"share/{package}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    description="Phase estimator and torque controllers of the hopper",
    license="Apache-2.0",
    entry_points={"console_scripts": [
        "estimator = hopper_control.estimator_node:main",
        "controller = hopper_control.controller_node:main",
    ]},
)
