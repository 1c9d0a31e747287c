<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ocean_current</name>
  <version>0.1.0</version>
  <description>Real-time 3-D ocean current field for underwater-vehicle simulation: a current database from reanalysis NetCDF, the paper's interpolation methods, and an rclpy node that turns vehicle poses into TwistStamped currents.</description>
  <maintainer email="maintainers@ocean-current.dev">ocean_current maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>ocean_current_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-netcdf4</exec_depend>
  <exec_depend>python3-pyproj</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-aiohttp</exec_depend>
  <!-- setup.py's install_requires, where rosdep has a key. These have none in rosdistro's
       rosdep/python.yaml (checked: no python3-cftime, python3-zarr, python3-numcodecs,
       python3-fsspec, python3-pyarrow, python3-threadpoolctl nor a rosbags key there; nor
       python3-dask / distributed for the [dask] extra), so rosdep cannot install them:
       `pip install cftime zarr numcodecs fsspec pyarrow rosbags threadpoolctl`
       (see the README's workspace section). Debian/Ubuntu ship python3-cftime and
       python3-threadpoolctl as apt packages. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
