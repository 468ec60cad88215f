from setuptools import setup

package = "hopper_bag"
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
    description="Rosbag2 (MCAP) recorder and bag tools of the hopper",
    license="Apache-2.0",
    entry_points={"console_scripts": ["recorder = hopper_bag.recorder_node:main",
                                      "view = hopper_bag.view_node:main"]},
)
