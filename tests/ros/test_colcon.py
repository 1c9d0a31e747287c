"""The path a ROS user takes: both packages built by colcon in a Jazzy workspace, and the
installed node (what `ros2 run ocean_current current_node` starts) answering a query."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import pytest
from ros_helpers import STARTUP, Client, Process, new_domain

from ocean_current_msgs.srv import QueryCurrent

pytestmark = pytest.mark.slow  # every test here starts processes

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
VENV = os.path.dirname(os.path.dirname(sys.executable))
PY = f"python{sys.version_info[0]}.{sys.version_info[1]}"


def _copy_tree(dst):
    tracked = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"],
                             cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    for rel in tracked:
        src = os.path.join(ROOT, rel)
        if os.path.isfile(src):
            os.makedirs(os.path.dirname(os.path.join(dst, rel)), exist_ok=True)
            shutil.copy2(src, os.path.join(dst, rel))


def test_colcon_workspace_build_and_run(tmp_path, default_db_path):
    ws = tmp_path / "ws"
    _copy_tree(ws / "src" / "ocean_current")
    env = dict(os.environ, AMENT_PREFIX_PATH=VENV, CMAKE_PREFIX_PATH=VENV,
               PATH=os.path.join(VENV, "bin") + os.pathsep + os.environ.get("PATH", ""))
    colcon = os.path.join(VENV, "bin", "colcon")
    listed = subprocess.run([colcon, "list", "--base-paths", "src/ocean_current",
                             "src/ocean_current/msg_defs"], cwd=ws, env=env, capture_output=True,
                            text=True, timeout=120)
    assert listed.returncode == 0, listed.stderr
    assert "ocean_current\tsrc/ocean_current\t(ros.ament_python)" in listed.stdout
    assert "ocean_current_msgs\tsrc/ocean_current/msg_defs/ocean_current_msgs\t" \
           "(ros.ament_cmake)" in listed.stdout
    built = subprocess.run([colcon, "build", "--base-paths", "src/ocean_current",
                            "src/ocean_current/msg_defs", "--cmake-args",
                            f"-DPython3_EXECUTABLE={sys.executable}", "-DBUILD_TESTING=OFF"],
                           cwd=ws, env=env, capture_output=True, text=True, timeout=600)
    assert built.returncode == 0, built.stdout[-3000:] + built.stderr[-3000:]
    inst = ws / "install"
    # What `ros2 run ocean_current current_node` looks for.
    assert (inst / "ocean_current/share/ament_index/resource_index/packages/ocean_current"
            ).exists()
    assert (inst / "ocean_current/share/ocean_current/package.xml").exists()
    assert (inst / "ocean_current/share/ocean_current/config/ocean_current.yaml").exists()
    node_script = inst / "ocean_current/lib/ocean_current/current_node"
    assert node_script.exists()
    # Run the installed node from the workspace (as `source install/setup.bash` would set up).
    sites = [str(inst / pkg / "lib" / PY / "site-packages")
             for pkg in ("ocean_current", "ocean_current_msgs")]
    domain = new_domain()
    saved = {k: os.environ.get(k) for k in ("PYTHONPATH", "AMENT_PREFIX_PATH",
                                            "LD_LIBRARY_PATH")}
    os.environ["PYTHONPATH"] = os.pathsep.join(sites)
    os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join(
        [str(inst / "ocean_current"), str(inst / "ocean_current_msgs"), VENV])
    os.environ["LD_LIBRARY_PATH"] = os.pathsep.join(
        [str(inst / "ocean_current_msgs" / "lib"), os.path.join(VENV, "lib")]
        + ([saved["LD_LIBRARY_PATH"]] if saved["LD_LIBRARY_PATH"] else []))
    try:
        node = Process([str(node_script), "--ros-args", "-p", f"database:={default_db_path}",
                        "-p", "time:=2020-01"], domain, cwd=str(tmp_path))
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    client = Client(domain)
    try:
        q = client.node.create_client(QueryCurrent, "/query_current")
        assert q.wait_for_service(timeout_sec=STARTUP), \
            "the colcon-installed node did not come up"
        r = client.call(q, QueryCurrent.Request(latitude=29.0, longitude=118.0, depth=50.0))
        from ocean_current_core import CurrentDatabase, current_field
        with CurrentDatabase(default_db_path) as db:
            u, v = current_field(db, "2020-01").velocity(29.0, 118.0, 50.0, "spline")
        assert r.success and (r.velocity.x, r.velocity.y) == pytest.approx((u, v), abs=1e-12)
    finally:
        client.close()
        assert node.close() == 0, node.output
