"""ocean_current: the ROS 2 package (ament_python) and the pure-Python core.

Installs the ament index marker and package.xml through ``data_files`` so that ``ros2 run
ocean_current current_node`` finds the console scripts on a ROS install (setup.cfg puts them
under lib/ocean_current there).
"""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "ocean_current"

INSTALL_REQUIRES = [
    "numpy>=2.4.6,<3",                  # everywhere
    "scipy>=1.17.1,<2",                 # the spline and pchip methods, validation
    "netCDF4>=1.7.5.1.post1,<2",        # the readers (ingest, inspect), the default dataset
    "cftime>=1.6.6.1,<2",               # NetCDF and ARCO time axes, their calendars
    "pyproj>=3.7.2,<4",                 # projected grids (x/y in a CRS)
    "zarr>=3.1.6,<4",                   # the Zarr archive and ARCO stores
    "numcodecs>=0.16.6,<0.17",          # a local archive's chunks decoded without zarr's loop
    "fsspec>=2026.9.0",                 # archives and ARCO stores at an http(s):// URL
    "aiohttp>=3.14.5,<4",               # fsspec's HTTP file system
    "PyYAML>=6.0.4,<7",                 # bag metadata, the float's configuration
    "rosbags>=0.11.9,<0.12",            # current_recorder, bag-summary, bag-repair
    "matplotlib>=3.11.2,<4",            # the float's plots, the report's figures, bag plots
    "pyarrow>=26.0.1",                  # batch and ensembles: Parquet and CSV points in and out
    "threadpoolctl>=3.7.0,<4",          # batch tasks: BLAS on the task's own thread
]
EXTRAS_REQUIRE = {
    "dask": ["dask>=2026.8.0", "distributed>=2026.8.0"],  # batch --workers / --scheduler
}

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
    # Every import the installed commands make on their default paths (read from the imports):
    # compatible ranges, from the version requirements.txt pins (the one the tests run) to the
    # next major (the next minor for 0.x; none for the CalVer fsspec and dask, nor for pyarrow,
    # whose major moves every few months).
    install_requires=INSTALL_REQUIRES,
    # Optional parts, each refused at its use with "pip install 'ocean_current[EXTRA]'".
    extras_require=EXTRAS_REQUIRE,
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
