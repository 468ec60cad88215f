from glob import glob

from setuptools import setup

package = "hopper_bringup"
setup(
    name=package,
    version="0.1.0",
    packages=[package],
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{package}"]),
        (f"share/{package}", ["package.xml"]),
        (f"share/{package}/config", glob("config/*.yaml")),
        (f"share/{package}/launch", glob("launch/*.py")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    description="Launcher, configuration and tools of the hopper",
    license="Apache-2.0",
    entry_points={"console_scripts": ["hopper = hopper_bringup.cli:main",
                                      "graph = hopper_bringup.graph:main"]},
)
