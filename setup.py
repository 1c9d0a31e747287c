"""ocean_current: the ROS 2 package (ament_python) and the pure-Python core.

Installs the ament index marker and package.xml through ``data_files`` so that ``ros2 run
ocean_current current_node`` finds the console scripts on a ROS install (setup.cfg puts them
under lib/ocean_current there).
"""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "ocean_current"

setup(
    name=PACKAGE,
    version="0.1.0",
    description="Real-time 3-D ocean current field service for underwater-vehicle simulation",
    license="Apache-2.0",
    python_requires=">=3.10",
    packages=find_packages(include=["ocean_current_core", "ocean_current_core.*",
                                    "ocean_current_ros"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/data", ["data/make_default_dataset.py"]),
    ],
    install_requires=["numpy", "scipy", "netCDF4", "cftime", "pyproj", "PyYAML", "matplotlib",
                      "rosbags", "pyarrow"],
    extras_require={"dask": ["dask", "distributed"]},
    zip_safe=True,
    maintainer="ocean_current maintainers",
    maintainer_email="maintainers@ocean-current.dev",
    entry_points={
        "console_scripts": [
            "ocean-current = ocean_current_core.apps.cli:main",
            "current_node = ocean_current_ros.current_node:main",
            "current_recorder = ocean_current_ros.recorder:main",
            "current_demo_vehicle = ocean_current_ros.demo_vehicle:main",
        ],
    },
)
