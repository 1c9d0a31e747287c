"""``make demo``: the main job end to end on the embedded default data.

Prints what the database holds, then runs the node, a scripted vehicle (a lawnmower survey
publishing poses at 10 Hz) and the recorder, each in its own process, for a bounded time; then
summarises the bag (poses, currents, mean/max speed) and plots it. Every process discovers on
localhost only, in the ROS domain of the environment (the Makefile sets one).
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def executable(name: str) -> str:
    local = os.path.join(os.path.dirname(sys.executable), name)
    return local if os.path.exists(local) else (shutil.which(name) or name)


def ros_environment() -> dict:
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # never beyond this machine
    env.setdefault("ROS_DOMAIN_ID", "57")
    return env


def stop(proc: subprocess.Popen, timeout: float = 10.0) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=timeout)
    return proc.returncode


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="ocean-current-demo")
    p.add_argument("--db", required=True)
    p.add_argument("--out", default="out/demo")
    p.add_argument("--duration", type=float, default=15.0, help="vehicle run, seconds")
    p.add_argument("--vehicle", choices=("lawnmower", "float"), default="lawnmower",
                   help="the scripted survey, or the profiling float drifting with the node's "
                        "currents")
    a = p.parse_args(argv)
    env = ros_environment()
    oc = executable("ocean-current")
    print("== the database", flush=True)
    subprocess.run([oc, "info", "--db", a.db], check=True, env=env)
    subprocess.run([oc, "months", "--db", a.db], check=True, env=env)
    print("\n== a point query (spline, 30.2 N 131.3 E, 55 m)", flush=True)
    subprocess.run([oc, "query", "--db", a.db, "--time", "2020-01", "--lat", "30.2", "--lon",
                    "131.3", "--depth", "55"], check=True, env=env)
    os.makedirs(a.out, exist_ok=True)
    bag = os.path.join(a.out, "current_bag")
    if os.path.exists(bag):
        shutil.rmtree(bag)
    print(f"\n== node + vehicle + recorder for {a.duration:.0f} s "
          f"(ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}, localhost only)", flush=True)
    params = os.path.join(HERE, "config", "ocean_current.yaml")
    # The float dives to 100 m: deploy it offshore of the jet, where the sea is deeper.
    where = ["-p", "origin_longitude:=119.5"] if a.vehicle == "float" else []
    node = subprocess.Popen([executable("current_node"), "--ros-args", "--params-file", params,
                             "-p", f"database:={os.path.abspath(a.db)}", *where], env=env)
    procs = [node]
    try:
        time.sleep(2.0)
        recorder = subprocess.Popen([executable("current_recorder"), "--output", bag,
                                     "--duration", str(a.duration + 20)], env=env)
        procs.append(recorder)
        time.sleep(1.5)
        extra = ["--float", "--speedup", "1200"] if a.vehicle == "float" else []
        vehicle = subprocess.Popen([executable("current_demo_vehicle"), "--duration",
                                    str(a.duration), "--wait-subscribers", "2", *extra], env=env)
        procs.append(vehicle)
        vehicle.wait(timeout=a.duration + 30)
        time.sleep(1.0)
        stop(recorder)
    finally:
        for proc in reversed(procs):
            stop(proc)
    print("\n== the recorded bag", flush=True)
    plot = os.path.join(a.out, "current_along_track.png")
    subprocess.run([oc, "bag-summary", bag, "--plot", plot], check=True, env=env)
    print(f"\nbag: {bag}\nplot: {plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
