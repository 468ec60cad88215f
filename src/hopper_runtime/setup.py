from setuptools import setup

package = "hopper_runtime"
setup(
    name=package,
    version="0.1.0",
    packages=[package],
    package_data={package: ["fastdds.xml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{package}"]),
        (f"share/{package}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    description="The hopper graph's runtime: node main, hot loop, CPU placement, wire codecs",
    license="Apache-2.0",
)
