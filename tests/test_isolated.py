"""``scripts/isolated.sh``, which every test run, demo and benchmark that starts rclpy goes
through: where namespaces can be made (root, ``unshare``), the command sees only loopback and a
/dev/shm of its own, so that the shared-memory segments a killed DDS participant leaves behind
go with the run (a day of test runs had left 77 of them in the machine's /dev/shm, and a node
started beside them fell 1 s behind a 1 kHz pose stream); elsewhere the command runs as it is."""

from __future__ import annotations

import os
import shutil
import subprocess
import uuid

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(ROOT, "scripts", "isolated.sh")


def _namespaces() -> bool:
    if os.geteuid() != 0 or shutil.which("unshare") is None or shutil.which("ip") is None:
        return False
    return subprocess.run(["unshare", "-n", "-m", "--propagation", "private", "true"],
                          capture_output=True).returncode == 0


def test_the_command_sees_only_loopback_and_a_dev_shm_of_its_own():
    name = f"ocean-current-isolated-{uuid.uuid4().hex}"
    inside = subprocess.run(
        [SCRIPT, "sh", "-c", f"touch /dev/shm/{name} && ls /dev/shm && ip -o link show"],
        capture_output=True, text=True, timeout=60)
    assert inside.returncode == 0, inside.stderr
    assert name in inside.stdout.split()  # the command wrote it where it looked
    if not _namespaces():  # run as it is: nothing to check but that it ran
        os.remove(f"/dev/shm/{name}")
        return
    assert not os.path.exists(f"/dev/shm/{name}")  # gone with the namespace
    links = [line.split(":")[1].strip() for line in inside.stdout.splitlines() if ": " in line
             and "link/" in line]
    assert links == ["lo"], inside.stdout


def test_a_failing_command_fails_through_it():
    assert subprocess.run([SCRIPT, "sh", "-c", "exit 3"], timeout=60).returncode == 3
