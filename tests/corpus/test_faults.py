"""Faults: a run killed with ``kill -9``, two writers on one output, no writable cache folder, a full disk.

Each ends as promised: nothing half-written under the final name, stale temporaries removed by the next
run, one of two writers winning and the other refused with one line (exit 2), a full disk reported in
one line (exit 1).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from thermomap import _numba_cache
from thermomap.cli.main import main
from thermomap.io.atomic import atomic_dir, remove_stale_temporaries
from thermomap.testing.bad_inputs import Base

SRC = Path(__file__).parents[2] / "src"


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> Base:
    return Base.write(tmp_path_factory.mktemp("faults") / "base")


def _map(base: Base, out: Path) -> int:
    return main(["-q", "map", str(base.frames), "--calibration", str(base.calibration), "--out", str(out)])


def test_a_run_killed_with_kill_9_leaves_a_temporary_that_the_next_run_removes(
    base: Base, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "mapped"
    writer = (
        "import sys, time\n"
        "from thermomap.io.atomic import atomic_dir\n"
        "with atomic_dir(sys.argv[1]) as tmp:\n"
        "    (tmp / 'frame_0.pcd').write_bytes(b'x' * 100000)\n"
        "    print('writing', flush=True)\n"
        "    time.sleep(60)\n"
    )
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    proc = subprocess.Popen(
        [sys.executable, "-c", writer, str(out)], stdout=subprocess.PIPE, text=True, env=env
    )
    with proc:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "writing"
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    left = [p.name for p in tmp_path.iterdir()]
    assert not out.exists() and len(left) == 1 and left[0].startswith(f".mapped.{proc.pid}.")
    # a live writer's temporary is never taken: this process's own, and the next run's until it ends
    assert _map(base, out) == 0, capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mapped"]  # the stale one is gone


def test_a_live_writers_temporary_is_kept(tmp_path: Path) -> None:
    with atomic_dir(tmp_path / "out") as tmp:
        (tmp / "a").write_text("a")
        assert remove_stale_temporaries(tmp_path / "out") == [] and tmp.is_dir()
    assert (tmp_path / "out" / "a").read_text() == "a"


def test_two_writers_on_one_output_one_wins_the_other_is_refused(tmp_path: Path) -> None:
    target = tmp_path / "out"
    both_written = threading.Barrier(2)
    outcome: dict[str, str] = {}

    def write(name: str) -> None:
        try:
            with atomic_dir(target) as tmp:
                (tmp / "who").write_text(name)
                both_written.wait(10)
            outcome[name] = "won"
        except FileExistsError:
            outcome[name] = "refused"

    threads = [threading.Thread(target=write, args=(n,)) for n in ("a", "b")]
    for t in threads:
        t.start()
    for t in threads:
        t.join(20)
    assert sorted(outcome.values()) == ["refused", "won"]
    winner = next(n for n, o in outcome.items() if o == "won")
    assert (target / "who").read_text() == winner  # the finished folder was not replaced nor deleted
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


def test_a_second_simulate_never_deletes_a_finished_folder_without_overwrite(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "sim"
    out.mkdir()
    (out / "finished.txt").write_text("a finished recording\n")
    code = main(["-q", "simulate", "plate", "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and str(out) in err and "exists already" in err
    assert (out / "finished.txt").read_text() == "a finished recording\n"


def test_no_writable_cache_folder_falls_back_to_the_temporary_folder_then_to_no_cache(tmp_path: Path) -> None:
    unwritable = Path("/proc/self/thermomap-no-such")  # nobody, root included, creates files in /proc
    assert _numba_cache.cache_dir(tmp_path / "pkg", unwritable, tmp_path) is True  # the package's own
    chosen = _numba_cache.cache_dir(unwritable, unwritable, tmp_path)
    assert chosen == tmp_path / f"thermomap-numba-cache-{os.getuid()}" and chosen.is_dir()
    assert _numba_cache.cache_dir(unwritable, unwritable, unwritable) is False


def test_a_command_runs_without_a_writable_home(base: Base, tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("XDG_CACHE_HOME", "NUMBA_CACHE_DIR")}
    env.update(HOME="/proc/self/no-home", PYTHONPATH=str(SRC))
    out = tmp_path / "mapped"
    args = ["-q", "map", str(base.frames), "--calibration", str(base.calibration), "--out", str(out)]
    run = subprocess.run(
        [sys.executable, "-m", "thermomap", *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert run.returncode == 0, run.stderr
    assert (out / "temperature").is_dir() or any(out.iterdir())


@contextlib.contextmanager
def _tmpfs(folder: Path, size: str) -> Iterator[Path]:
    folder.mkdir()
    mounted = shutil.which("mount") is not None and (
        subprocess.run(
            ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)],
            capture_output=True,
            check=False,
        ).returncode
        == 0
    )
    if not mounted:
        pytest.skip("cannot mount a small tmpfs here (needs root and mount)")
    try:
        yield folder
    finally:
        subprocess.run(["umount", str(folder)], check=False)


def test_a_full_disk_is_one_line_and_leaves_nothing(
    base: Base, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with _tmpfs(tmp_path / "small", "24k") as disk:
        out = disk / "mapped"
        code = _map(base, out)
        err = capsys.readouterr().err.strip()
        assert code == 1 and len(err.splitlines()) == 1 and "no space left on the disk" in err, err
        assert list(disk.iterdir()) == []  # neither the output nor a temporary
