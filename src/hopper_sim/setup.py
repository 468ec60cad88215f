from setuptools import setup

package = "hopper_sim"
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
    description="Hybrid model of the McGill hopper and its plant node",
    license="Apache-2.0",
    entry_points={"console_scripts": ["plant = hopper_sim.plant_node:main"]},
)
