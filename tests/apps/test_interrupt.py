"""Ctrl-C anywhere in ``ocean-current`` (issue 20, item 10): one line on stderr, exit 130, and
nothing half-written: the outputs (float, report, validate, ensemble, bag-summary's plot) are
written aside and renamed, so an interrupted command leaves its output as it was. Real
processes, a real SIGINT, sent while they write; every wait bounded."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from nc_factory import write_grid

from ocean_current_core import CurrentDatabase
from ocean_current_core.apps.outputs import sigint_held, staged_dir, staged_file
from ocean_current_core.errors import InvalidQueryError

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CLI = [sys.executable, "-m", "ocean_current_core.apps.cli"]
WAIT_S = 240.0  # the longest wait for a moment to interrupt at (a busy 2-core machine)


@pytest.fixture(scope="module")
def small_db(tmp_path_factory):
    """A 12 x 10 column grid, 4 levels, two days: floats and reports take seconds."""
    tmp = tmp_path_factory.mktemp("interrupt")
    rng = np.random.default_rng(3)
    u = rng.normal(0.1, 0.05, (2, 4, 10, 12))
    nc = write_grid(tmp / "s.nc", lon=130 + 0.1 * np.arange(12), lat=20 + 0.1 * np.arange(10),
                    depth=[0.0, 20.0, 60.0, 150.0], times=(0.0, 1.0), u=u, v=-u, dtype="f8")
    path = tmp / "s.db"
    with CurrentDatabase(path, create=True) as db:
        db.ingest([str(nc)])
    return str(path)


class Running:
    """A command run as a real process, its stderr read line by line as it comes."""

    def __init__(self, *args) -> None:
        self.proc = subprocess.Popen([*CLI, *map(str, args)], cwd=ROOT, text=True,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        self.err: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.err.append(line.rstrip("\n"))

    def wait_for(self, condition, what: str) -> None:
        """Poll ``condition()`` until it holds (bounded); fail if the process ended first."""
        deadline = time.monotonic() + WAIT_S
        while not condition():
            if self.proc.poll() is not None:
                pytest.fail(f"the command ended (status {self.proc.returncode}) before {what}:"
                            f" {self.err[-5:]}")
            if time.monotonic() > deadline:
                self.proc.kill()
                pytest.fail(f"no {what} within {WAIT_S:.0f} s")
            time.sleep(0.02)

    def interrupt(self) -> int:
        self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(timeout=120)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            pytest.fail("the command did not end within 120 s of SIGINT")
        self._reader.join(timeout=10)
        return self.proc.returncode

    def check_interrupted(self) -> None:
        assert self.interrupt() == 130, self.err
        assert not any("Traceback" in x for x in self.err), "\n".join(self.err)
        assert self.err[-1] == "ocean-current: interrupted", self.err
        assert sum("interrupted" in x for x in self.err) == 1


def staging(parent) -> list[str]:
    return [n for n in os.listdir(parent) if ".partial-" in n]


def staged_files(parent, suffix: str) -> bool:
    return any(f.endswith(suffix) for d in staging(parent)
               for f in (os.listdir(os.path.join(parent, d))
                         if os.path.isdir(os.path.join(parent, d)) else []))


def snapshot_of(folder) -> dict[str, bytes]:
    return {n: open(os.path.join(folder, n), "rb").read() for n in sorted(os.listdir(folder))}


@pytest.mark.slow
def test_float_interrupted_while_writing_leaves_no_output(small_db, tmp_path):
    out = tmp_path / "f"
    run = Running("float", "--db", small_db, "--origin-lat", 20.45, "--origin-lon", 130.55,
                  "--cycles", 2, "--out", out)
    # The first method's CSV is written, the others' floats still running.
    run.wait_for(lambda: staged_files(tmp_path, "float_nearest.csv"), "the first CSV")
    run.check_interrupted()
    assert not out.exists() and staging(tmp_path) == []


@pytest.mark.slow
def test_float_interrupted_keeps_an_existing_output_folder_as_it_was(small_db, tmp_path):
    out = tmp_path / "f"
    out.mkdir()
    (out / "float_nearest.csv").write_text("an earlier run's file\n")
    (out / "notes.txt").write_text("the user's own file\n")
    before = snapshot_of(out)
    run = Running("float", "--db", small_db, "--origin-lat", 20.45, "--origin-lon", 130.55,
                  "--cycles", 2, "--out", out)
    run.wait_for(lambda: staged_files(tmp_path, "float_nearest.csv"), "the first CSV")
    run.check_interrupted()
    assert snapshot_of(out) == before and staging(tmp_path) == []


@pytest.mark.slow
def test_report_interrupted_while_writing_its_figures(small_db, tmp_path):
    out = tmp_path / "rep"
    run = Running("report", "--db", small_db, "--out", out, "--bench-points", 1000,
                  "--float-cycles", 1)
    run.wait_for(lambda: staged_files(tmp_path, "profile.png"), "the first figure")
    run.check_interrupted()
    assert not out.exists() and staging(tmp_path) == []


@pytest.mark.slow
def test_validate_interrupted_writes_no_output(small_db, tmp_path):
    # The validation of the small grid ends a few tenths of a second after its first
    # progress line: on a busy machine the Ctrl-C can come after it ended (its output then
    # written in full, as it should be). Such a run interrupted nothing: it is run again, up
    # to 5 times, and every run the Ctrl-C did interrupt must leave nothing behind.
    for attempt in range(5):
        out = tmp_path / f"val{attempt}"
        run = Running("validate", "--db", small_db, "--out", out)
        run.wait_for(lambda err=run.err: any(x.startswith("validat") or "hold-out" in x or
                                             "/" in x for x in err), "validation progress")
        if run.interrupt() in (0, -signal.SIGINT) and "ocean-current: interrupted" not in \
                run.err:
            assert out.is_dir() and (out / "validation.json").exists(), run.err
            continue  # it had ended (or was ending) before the Ctrl-C
        assert run.proc.returncode == 130, run.err
        assert not any("Traceback" in x for x in run.err), "\n".join(run.err)
        assert run.err[-1] == "ocean-current: interrupted", run.err
        assert not out.exists() and staging(tmp_path) == []
        return
    pytest.fail("the validation ended before the Ctrl-C in 5 runs of 5")


@pytest.mark.slow
def test_ingest_interrupted_leaves_no_new_database(tmp_path):
    files = []
    for k in range(6):
        u = np.random.default_rng(k).normal(0, 0.2, (4, 5, 40, 60))
        files.append(str(write_grid(tmp_path / f"m{k}.nc", lon=np.arange(60.0),
                                    lat=np.arange(40.0) - 20, depth=[0.0, 10, 20, 50, 100],
                                    times=tuple(10.0 * k + np.arange(4)), u=u, v=u)))
    db = tmp_path / "new.db"
    run = Running("ingest", "--db", db, *files)
    run.wait_for(lambda: os.path.exists(db), "the database file")
    run.check_interrupted()
    assert not db.exists() and not (tmp_path / "new.db-wal").exists()


# ---------------------------------------------------------------------------- in-process
def test_staged_dir_is_renamed_into_place_only_at_the_end(tmp_path):
    out = tmp_path / "a" / "b"
    with staged_dir(str(out)) as stage:
        assert not out.exists() and os.path.dirname(stage) == str(tmp_path / "a")
        with open(os.path.join(stage, "x.csv"), "w") as fh:
            fh.write("1\n")
    assert (out / "x.csv").read_text() == "1\n" and staging(tmp_path / "a") == []
    assert oct(out.stat().st_mode & 0o777) != oct(0o700)  # as os.makedirs makes it


def test_staged_dir_on_a_real_sigint_mid_write(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "old.csv").write_text("old\n")
    with pytest.raises(KeyboardInterrupt):
        with staged_dir(str(out)) as stage:
            with open(os.path.join(stage, "old.csv"), "w") as fh:
                fh.write("half")
                os.kill(os.getpid(), signal.SIGINT)  # Python raises at the next bytecode
                fh.write(" of a new file\n")
    assert snapshot_of(out) == {"old.csv": b"old\n"} and staging(tmp_path) == []


def test_sigint_during_the_renames_waits_for_them(tmp_path):
    with pytest.raises(KeyboardInterrupt):
        with sigint_held():
            os.kill(os.getpid(), signal.SIGINT)
            (tmp_path / "done").write_text("the block ran to its end\n")
    assert (tmp_path / "done").exists()
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_staged_file_keeps_the_extension_and_cleans_up(tmp_path):
    target = tmp_path / "plot.png"
    with pytest.raises(RuntimeError):
        with staged_file(str(target), "--plot") as tmp:
            assert tmp.endswith(".png")
            open(tmp, "w").write("partial")
            raise RuntimeError("failed while writing")
    assert os.listdir(tmp_path) == []
    with staged_file(str(target), "--plot") as tmp:
        open(tmp, "w").write("whole")
    assert target.read_text() == "whole" and os.listdir(tmp_path) == ["plot.png"]


def test_an_output_folder_that_is_a_file_is_refused_before_any_work(tmp_path):
    f = tmp_path / "f"
    f.write_text("not a folder")
    with pytest.raises(InvalidQueryError, match=r"--out .*/f is a file, not a directory"):
        with staged_dir(str(f)):
            pytest.fail("the block ran")
    assert f.read_text() == "not a folder"


CLEANUP_FAILS = """
import os, signal, sys, time
from ocean_current_core.apps import cli
def compact(a):
    fd = os.open(os.devnull, os.O_RDONLY)
    try:
        os.kill(os.getpid(), signal.SIGINT)  # the Ctrl-C, while the command works
        time.sleep(30)
    finally:
        os.close(fd)
        os.close(fd)  # cleanup cut short, failing in its turn (as shutil.rmtree's can)
cli.cmd_compact = compact
sys.exit(cli.main(["compact", "--db", "x.zarr"]))
"""


@pytest.mark.parametrize("sigint", [True, False])
def test_an_interruption_that_surfaces_as_another_error_is_an_interruption(sigint, tmp_path):
    code = CLEANUP_FAILS if sigint else CLEANUP_FAILS.replace(
        "os.kill(os.getpid(), signal.SIGINT)", "pass").replace("time.sleep(30)", "pass")
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, text=True,
                       capture_output=True, timeout=120,
                       env=dict(os.environ, PYTHONPATH=ROOT))
    if sigint:
        assert (r.returncode, r.stderr) == (130, "ocean-current: interrupted\n")
    else:  # the same failure without a Ctrl-C is a bug, and shows as one
        assert r.returncode == 1 and "OSError: [Errno 9] Bad file descriptor" in r.stderr


def test_the_command_line_leaves_python_s_ctrl_c_handler_as_it_found_it(tmp_path):
    from ocean_current_core.apps import cli
    with pytest.raises(SystemExit):
        cli.main(["--version"])
    assert cli.main(["compact", "--db", str(tmp_path / "none")]) == 2
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
