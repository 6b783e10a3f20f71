"""The fault classes of the reliability issue, through the real command line.

1. resource budget: sizes that cannot fit are refused (exit 2, one line) under an
   address-space limit, quickly;
2. SIGTERM / SIGINT during ``report``: workers end, staging is removed, the output directory
   is the complete old or the complete new report, exit 143 / 130 with one line;
3. stale files: the output directory holds the files of one build;
4. unwritable targets are found before any work;
5. ``--csv`` conventions;
6. sensor faults (a non-finite measurement) in each controller and through the engine;
7. exact one-line error messages naming the right field, no warning lines;
8. closed pipes (``| head``) end quietly.

Subprocess tests use small settings; the report's publishing moments use a stand-in for the
computation (the machinery under test — the command, the signal handling, the publishing —
is the real one) and one test interrupts a real report while its workers compute.
"""

from __future__ import annotations

import json
import math
import os
import resource
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from quadanalysis.cli import main
from quadanalysis.controllers.registry import build_controller
from quadanalysis.params import QuadParams
from quadanalysis.publish import MANIFEST
from quadanalysis.references import Step
from quadanalysis.simulate import HoverPlant, simulate

P = QuadParams()
ROOT = Path(__file__).resolve().parent.parent
ADDRESS_SPACE = 4 * 1024**3  # bytes: far below what the refused settings would allocate


@pytest.fixture(scope="module", autouse=True)
def _kernels_in_the_disk_cache():
    """The numba kernels compiled into the disk cache before a command here is signalled.

    With a cold cache (a fresh clone, the suite on both cores) the report's main process
    compiles its kernels while the workers run the campaign, and a SIGTERM then was not
    acted on within 30 s: a known fault of the command, written down in bench/README.md, not
    what these tests are about (the signal handling of a computing report)."""
    from quadanalysis import compiled

    if compiled.enabled():
        from quadanalysis.compiled import sixdof, uncertain

        compiled.warm_up()
        uncertain.warm_up()
        sixdof.warm_up()


def _env(**extra: str) -> dict[str, str]:
    env = dict(os.environ)
    env.pop("QUADANALYSIS_TEST_PAUSE", None)
    env.setdefault("MPLBACKEND", "Agg")
    env.update(extra)
    return env


def _limit_address_space() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (ADDRESS_SPACE, ADDRESS_SPACE))


def cli(*args: str, env: dict[str, str] | None = None, limit: bool = False,
        cwd: Path | None = None, timeout: float = 120) -> subprocess.CompletedProcess:  # fmt: skip
    return subprocess.run(
        [sys.executable, "-m", "quadanalysis", *args],
        capture_output=True,
        text=True,
        env=env or _env(),
        cwd=cwd,
        timeout=timeout,
        preexec_fn=_limit_address_space if limit else None,
        check=False,
    )


def _one_error_line(done: subprocess.CompletedProcess) -> str:
    lines = done.stderr.splitlines()
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith("quadanalysis: error: "), lines[0]
    assert "Traceback" not in done.stderr and "Warning" not in done.stderr
    return lines[0]


# ============================================================================ 1. resources

RESOURCE_CASES = [
    (["simulate", "--controller", "open-loop", "--thrust", "0", "--duration", "1e9"], "",
     ["--duration=1e+09"]),
    (["simulate", "--controller", "open-loop", "--thrust", "0", "--duration", "1e5"], "",
     ["--duration=100000"]),
    (["robustness", "--samples", "1000000000"], "", ["--samples=1000000000"]),
    (["simulate", "--controller", "pid"], "[simulation]\nplant_step = 1e-9\n",
     ["[simulation] plant_step=1e-09"]),
    (["simulate", "--controller", "pid"], "[simulation]\nplant_step = 1e-7\n[pid]\ndt = 1e-7\n",
     ["[pid] dt=1e-07"]),
    (["simulate", "--controller", "pid"], "[mpc]\nNc = 100000\nNp = 100000\n",
     ["[mpc] Np=100000", "Nc=100000"]),
    (["stability"], "[mpc]\nNp = 9223372036854775807\n", ["[mpc] Np=9223372036854775807"]),
    (["report", "--out", "never"], "[simulation]\nplant_step = 1e-9\n",
     ["[simulation] plant_step=1e-09"]),
    (["stability"], "[simulation]\nplant_step = 1e-8\n", ["[simulation] plant_step=1e-08"]),
    (["robustness"], "[robustness]\nsweep_points = 100000000\n",
     ["[robustness] sweep_points=100000000"]),
    (["robustness"], "[robustness]\nsamples = 100000000\n", ["[robustness] samples=100000000"]),
    (["simulate", "--controller", "mpc", "--duration", "1e7"], "", ["--duration=1e+07"]),
]  # fmt: skip


@pytest.mark.parametrize(("args", "config", "named"), RESOURCE_CASES)
def test_resource_estimates_over_the_budget_are_refused_quickly(tmp_path, args, config, named):
    if config:
        (tmp_path / "c.toml").write_text(config)
        args = [*args, "--config", str(tmp_path / "c.toml")]
    start = time.monotonic()
    done = cli(*args, limit=True, cwd=tmp_path)
    elapsed = time.monotonic() - start
    assert done.returncode == 2, done.stderr
    line = _one_error_line(done)
    for text in named:
        assert text in line
    assert "memory" in line or "work" in line
    assert elapsed < 30, elapsed  # refused from the settings, before allocating
    assert sorted(p.name for p in tmp_path.iterdir()) == (["c.toml"] if config else [])


def test_the_budget_can_be_raised_and_lowered(capfd, monkeypatch, tmp_path):
    # lowered: the default simulate no longer fits; the line names the variable
    monkeypatch.setenv("QUADANALYSIS_MEMORY_BUDGET", "1 MB")
    status, err = _run(capfd, "simulate", "--controller", "pid")
    assert status == 2 and len(err.splitlines()) == 1 and "QUADANALYSIS_MEMORY_BUDGET" in err
    monkeypatch.delenv("QUADANALYSIS_MEMORY_BUDGET")
    (tmp_path / "c.toml").write_text('[limits]\nmemory = "1MB"\n')
    status, err = _run(
        capfd, "simulate", "--controller", "pid", "--config", str(tmp_path / "c.toml")
    )
    assert status == 2 and "[limits] memory" in err
    # raised: a 100 s run (1e5 records, about 100 MB by the estimate) refused at 50 MB runs
    args = ["simulate", "--controller", "open-loop", "--thrust", "6.4", "--duration", "100"]
    monkeypatch.setenv("QUADANALYSIS_MEMORY_BUDGET", "50 MB")
    status, err = _run(capfd, *args)
    assert status == 2 and "--duration=100" in err and len(err.splitlines()) == 1
    monkeypatch.setenv("QUADANALYSIS_MEMORY_BUDGET", "1 GB")
    status, err = _run(capfd, *args)
    assert status == 0, err


@pytest.mark.parametrize(
    ("text", "named"),
    [
        ('[limits]\nmemory = "lots"\n', "[limits] memory='lots'"),
        ("[limits]\nwork = -1\n", "[limits] work=-1"),
        ("[limits]\ncpu = 1\n", "[limits] cpu is unknown"),
    ],
)
def test_bad_limits_are_named(capsys, tmp_path, text, named):
    (tmp_path / "c.toml").write_text(text)
    assert main(["stability", "--config", str(tmp_path / "c.toml")]) == 2
    err = capsys.readouterr().err
    assert named in err and len(err.splitlines()) == 1


def test_a_bad_budget_variable_is_named(capsys, monkeypatch):
    monkeypatch.setenv("QUADANALYSIS_WORK_BUDGET", "forever")
    assert main(["stability"]) == 2
    err = capsys.readouterr().err
    assert "QUADANALYSIS_WORK_BUDGET='forever'" in err and len(err.splitlines()) == 1


def test_a_huge_config_file_is_refused(capsys, tmp_path):
    path = tmp_path / "big.toml"
    path.write_text("# padding\n" * 200_000)
    assert main(["stability", "--config", str(path)]) == 2
    assert "larger than" in capsys.readouterr().err


# ================================================================ 2-3. signals, publishing

#: Runs the real command with the computation replaced by a stand-in: "publish" builds a tiny
#: report tagged $TAG at once, "busy" keeps both workers sleeping.
STAND_IN = textwrap.dedent(
    """
    import os, sys, time

    def fake_collect(config, progress=None, **options):
        tag = os.environ["TAG"]
        results = {"tag": tag, "summary": {"failed_sections": [], "failed_figures": []}}
        figures = {f"fig{i}": {"svg": f"<svg>{tag}</svg>".encode(), "png": tag.encode()}
                   for i in range(3, 10)}
        if tag == "old":
            figures["extra"] = {"svg": b"<svg>old</svg>", "png": b"old"}
        from quadanalysis import report
        return report.Collected.done(results, figures)

    def busy_study(config, progress=None, *, executor=None, **hooks):
        futures = [executor.submit(time.sleep, 120) for _ in range(2)]
        executor.pool.pool  # the workers are up (asked for before, a task runs here)
        print("stand-in: workers busy", file=sys.stderr, flush=True)
        for future in futures:
            future.result()

    if __name__ == "__main__":
        from quadanalysis import report
        if sys.argv[1] == "publish":
            report.collect_pending = fake_collect
            report.render_html = lambda results, figures: f"<html>{results['tag']}</html>"
            report.render_pdf = lambda html: b"%PDF " + html.encode()
        else:
            report.run_study = busy_study
        from quadanalysis.cli import main
        sys.exit(main(sys.argv[2:]))
    """
)


@pytest.fixture()
def stand_in(tmp_path):
    path = tmp_path / "stand_in.py"
    path.write_text(STAND_IN)
    return path


def _start(script: Path, mode: str, out: Path, *args: str, **env: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, str(script), mode, "report", "--out", str(out), "--quiet", *args],
        stderr=subprocess.PIPE,
        text=True,
        env=_env(**env),
        cwd=out.parent,
        start_new_session=True,  # its own process group: the workers are found by it
    )


def _kill_group(process: subprocess.Popen) -> None:
    """End the command and every process of its group (its workers, the forkserver): only
    when a test has failed before checking for survivors, never before that check."""
    process.kill()
    try:
        os.killpg(process.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def _group(pgid: int) -> list[int]:
    members = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as stream:
                    fields = stream.read().rsplit(")", 1)[1].split()
                if int(fields[2]) == pgid and fields[0] != "Z":
                    members.append(int(entry))
            except (OSError, IndexError, ValueError):
                pass
    return members


def _survivors(pgid: int, wait: float = 10.0) -> list[int]:
    deadline = time.monotonic() + wait
    while time.monotonic() < deadline:
        left = _group(pgid)
        if not left:
            return []
        time.sleep(0.1)
    return _group(pgid)


def _snapshot(out: Path) -> dict[str, bytes]:
    return {p.relative_to(out).as_posix(): p.read_bytes() for p in out.rglob("*") if p.is_file()}


def _build(script: Path, out: Path, tag: str, fmt: str = "both") -> dict[str, bytes]:
    done = subprocess.run(
        [sys.executable, str(script), "publish", "report", "--out", str(out), "--quiet",
         "--format", fmt],
        capture_output=True, text=True, env=_env(TAG=tag), cwd=out.parent, timeout=120,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    return _snapshot(out)


@pytest.fixture(scope="module")
def old_report(tmp_path_factory) -> Path:
    """The stand-in's "old" report (``--format both``), built once by the real command; each
    test that starts from it gets a copy (:func:`_old_build`)."""
    base = tmp_path_factory.mktemp("old-report")
    script = base / "stand_in.py"
    script.write_text(STAND_IN)
    _build(script, base / "out", "old")
    return base / "out"


def _old_build(old_report: Path, out: Path) -> dict[str, bytes]:
    """``out`` holding the "old" report (a copy of :func:`old_report`): its files."""
    shutil.copytree(old_report, out, symlinks=True)
    return _snapshot(out)


def _tags(files: dict[str, bytes]) -> set[str]:
    tags = set()
    for name, data in files.items():
        if name != MANIFEST and name != "notes.txt":
            tags |= {t for t in ("old", "new") if t.encode() in data}
    return tags


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
@pytest.mark.parametrize(
    ("signum", "point", "outcome"),
    [
        (signal.SIGTERM, "staged", "old"),
        (signal.SIGINT, "before-swap", "old"),
        (signal.SIGTERM, "after-swap", "new"),
        (signal.SIGINT, "after-swap", "new"),
    ],
)
def test_signal_during_publishing(tmp_path, stand_in, old_report, signum, point, outcome):
    out = tmp_path / "out"
    old = _old_build(old_report, out)
    (out / "notes.txt").write_text("mine")  # no build wrote it: kept in any case
    process = _start(stand_in, "publish", out, "--format", "html", TAG="new",
                     QUADANALYSIS_TEST_PAUSE=point)  # fmt: skip
    try:
        line = process.stderr.readline()
        assert f"paused at {point}" in line
        process.send_signal(signum)
        status = process.wait(timeout=30)
        err = process.stderr.read()
    except BaseException:
        _kill_group(process)  # the test failed here: leave nothing running
        raise
    finally:
        process.kill()
    assert status == 128 + signum, err
    assert err.splitlines() == [f"quadanalysis: interrupted by {signal.Signals(signum).name}"]
    files = _snapshot(out)
    assert files.pop("notes.txt") == b"mine"
    assert _tags(files) == {outcome}
    if outcome == "old":
        assert files == old
    else:
        assert "report.pdf" not in files and "figures/extra.svg" not in files  # stale: gone
        assert json.loads(files[MANIFEST])["files"] == sorted(set(files) - {MANIFEST})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "stand_in.py"]  # no staging
    assert _survivors(process.pid) == []


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_signal_ends_busy_workers_at_once(tmp_path, stand_in, old_report, signum):
    out = tmp_path / "out"
    old = _old_build(old_report, out)
    process = _start(stand_in, "busy", out)
    try:
        assert "workers busy" in process.stderr.readline()
        assert len(_group(process.pid)) >= 3  # this process and its two workers
        start = time.monotonic()
        process.send_signal(signum)
        status = process.wait(timeout=30)
        took = time.monotonic() - start
        err = process.stderr.read()
    except BaseException:
        _kill_group(process)  # the test failed here: leave nothing running
        raise
    finally:
        process.kill()
    assert status == 128 + signum, err
    assert err.splitlines() == [f"quadanalysis: interrupted by {signal.Signals(signum).name}"]
    assert took < 10  # the workers' 120 s tasks were not waited for
    assert _survivors(process.pid) == []
    assert _snapshot(out) == old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "stand_in.py"]


def _tgkill():
    import ctypes

    try:
        return ctypes.CDLL(None, use_errno=True).tgkill
    except (OSError, AttributeError):
        return None


@pytest.mark.skipif(_tgkill() is None, reason="needs Linux tgkill")
def test_a_signal_delivered_to_another_thread_still_interrupts(tmp_path, stand_in, old_report):
    # The kernel may hand a process's signal to any thread not blocking it (BLAS threads):
    # the main thread, waiting on a worker's result, must still be interrupted.
    out = tmp_path / "out"
    old = _old_build(old_report, out)
    process = _start(stand_in, "busy", out)
    try:
        assert "workers busy" in process.stderr.readline()
        candidates = []
        for tid in os.listdir(f"/proc/{process.pid}/task"):
            with open(f"/proc/{process.pid}/task/{tid}/status") as stream:
                blocked = next(int(line.split()[1], 16) for line in stream
                               if line.startswith("SigBlk"))  # fmt: skip
            if int(tid) != process.pid and not blocked & (1 << (signal.SIGTERM - 1)):
                candidates.append(int(tid))
        if not candidates:
            pytest.skip("no thread besides the main one takes SIGTERM here")
        assert _tgkill()(process.pid, candidates[0], int(signal.SIGTERM)) == 0
        status = process.wait(timeout=30)
        err = process.stderr.read()
    except BaseException:
        _kill_group(process)  # the test failed here: leave nothing running
        raise
    finally:
        process.kill()
    assert status == 143 and err.splitlines() == ["quadanalysis: interrupted by SIGTERM"]
    assert _survivors(process.pid) == [] and _snapshot(out) == old


def _real_report(cwd: Path, out: Path, *args: str, **env: str) -> subprocess.Popen:
    """``quadanalysis report --out out --quiet`` itself (no stand-in), in a session of its
    own (its group: the command, its server and workers), its stderr piped; ``env`` added to
    its environment."""
    return subprocess.Popen(
        [sys.executable, "-m", "quadanalysis", "report", "--out", str(out), "--quiet", *args],
        stderr=subprocess.PIPE, text=True, env=_env(**env), cwd=cwd, start_new_session=True,
    )  # fmt: skip


def _signal_after_the_server_starts(
    process: subprocess.Popen, delay: float, signum: int, before=None
) -> tuple[int, str, float]:
    """Send ``signum`` ``delay`` s after the command's workers' server started (``before()``
    is asserted first): its exit status, its stderr to the end (every process holding the
    pipe has exited then) and the seconds from the signal to that end."""
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not _server_started(process.pid):
            time.sleep(0.01)
        time.sleep(delay)
        assert process.poll() is None, process.stderr.read()
        assert before is None or before()
        process.send_signal(signum)
        start = time.monotonic()
        status = process.wait(timeout=60)
        err = process.stderr.read()
        took = time.monotonic() - start
    except BaseException:
        _kill_group(process)
        raise
    finally:
        process.kill()
    return status, err, took


def test_sigterm_during_a_real_report(tmp_path, stand_in, old_report):
    """The real computation: SIGTERM while the robustness campaign runs on the workers."""
    out = tmp_path / "out"
    old = _old_build(old_report, out)
    config = tmp_path / "light.toml"
    # a campaign long enough that the signal lands while the workers compute (forked workers
    # start at once, and a tiny campaign could end before the test sees them busy)
    config.write_text("[robustness]\nreport_samples = 400\n")
    process = _real_report(tmp_path, out, "--config", str(config))
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not _workers_computing(process.pid):
            time.sleep(0.05)
        assert process.poll() is None, process.stderr.read()
        process.send_signal(signal.SIGTERM)
        status = process.wait(timeout=30)
        err = process.stderr.read()
    except BaseException:
        _kill_group(process)  # the test failed here: leave nothing running
        raise
    finally:
        process.kill()
    assert status == 143
    assert err.splitlines() == ["quadanalysis: interrupted by SIGTERM"]
    assert _survivors(process.pid) == []
    assert _snapshot(out) == old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["light.toml", "out", "stand_in.py"]


def _server_started(pgid: int) -> bool:
    """The forkserver server is running: a child of the command that runs its main."""
    for pid in _group(pgid):
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as stream:
                if b"multiprocessing.forkserver" in stream.read():
                    return True
        except OSError:
            continue
    return False


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_the_report_module_imports_stops_the_server_too(tmp_path, signum):
    """The workers' server starts before this process imports the report, and imports for a
    few seconds: a signal in between ends the command and the server at once, never leaving
    the server importing (and loading kernels) on its own after the command has exited."""
    process = _real_report(tmp_path, tmp_path / "out")
    # 0.3 s: the command is importing the report then (about a second)
    status, err, took = _signal_after_the_server_starts(process, 0.3, signum)
    assert status == 128 + signum, err
    assert err.splitlines() == [f"quadanalysis: interrupted by {signal.Signals(signum).name}"], err
    # not after the server's imports: left to itself, the server went on importing for about
    # 2 s after the command had exited, holding its stderr open
    assert took < 1.0
    assert _survivors(process.pid, wait=0.3) == []  # the server ended with the command
    assert not (tmp_path / "out").exists()


def _workers_forked(pgid: int) -> int:
    """How many processes of the group the forkserver server has forked (its children)."""
    servers = set()
    members = _group(pgid)
    for pid in members:
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as stream:
                if b"multiprocessing.forkserver" in stream.read():
                    servers.add(pid)
        except OSError:
            continue
    forked = 0
    for pid in members:
        try:
            with open(f"/proc/{pid}/stat") as stream:
                forked += int(stream.read().rsplit(")", 1)[1].split()[1]) in servers
        except (OSError, IndexError, ValueError):
            continue
    return forked


def test_a_signal_while_the_workers_wait_for_their_server_does_not_wait_with_them(tmp_path):
    """With an empty kernel cache the server compiles the kernels before it forks a worker
    (some 25 s): a signal meanwhile ends the command at once; it used to wait for the first
    worker, to end it."""
    process = _real_report(tmp_path, tmp_path / "out", NUMBA_CACHE_DIR=str(tmp_path / "kernels"))
    # 4 s: the command has imported the report and runs the scenarios; the server is still
    # compiling, no worker forked yet
    status, err, took = _signal_after_the_server_starts(
        process, 4.0, signal.SIGTERM, lambda: _workers_forked(process.pid) == 0
    )
    assert status == 143, err
    assert err.splitlines() == ["quadanalysis: interrupted by SIGTERM"], err
    assert took < 3.0  # not the server's compilation (about 20 s more)
    assert _survivors(process.pid, wait=0.3) == []
    assert not (tmp_path / "out").exists()


def _workers_computing(pgid: int) -> bool:
    """Two processes of the group besides the leader have used CPU (imports done, working):
    spawned workers, or workers forked from the forkserver server (a child of the leader,
    whose own children they are)."""
    busy = 0
    for pid in _group(pgid):
        if pid == pgid:
            continue
        try:
            with open(f"/proc/{pid}/stat") as stream:
                fields = stream.read().rsplit(")", 1)[1].split()
            with open(f"/proc/{pid}/cmdline", "rb") as stream:
                cmdline = stream.read()
        except OSError:
            continue
        forked = b"forkserver" in cmdline and int(fields[1]) != pgid
        is_worker = b"spawn_main" in cmdline or forked
        ticks = int(fields[11]) + int(fields[12])
        busy += is_worker and ticks > 2.0 * os.sysconf("SC_CLK_TCK")
    return busy >= 2


def test_stale_report_pdf_is_gone_after_an_html_build(tmp_path, stand_in, old_report):
    out = tmp_path / "out"
    old = _old_build(old_report, out)
    assert "report.pdf" in old and "figures/extra.png" in old
    new = _build(stand_in, out, "new", fmt="html")
    assert "report.pdf" not in new and "figures/extra.png" not in new
    assert _tags(new) == {"new"}


# ============================================================================ 4-5. output targets


@pytest.fixture()
def unwritable(tmp_path):
    """A directory nobody (not even root) can create files in."""
    directory = tmp_path / "locked"
    directory.mkdir()
    if os.geteuid() != 0:
        directory.chmod(0o555)
        yield directory
        directory.chmod(0o755)
        return
    chattr = shutil.which("chattr")
    if (
        chattr
        and subprocess.run([chattr, "+i", str(directory)], capture_output=True).returncode == 0
    ):
        yield directory
        subprocess.run([chattr, "-i", str(directory)], capture_output=True)
        return
    yield Path("/proc")  # root cannot create entries there either


def test_unwritable_out_is_found_before_any_work(tmp_path, unwritable):
    start = time.monotonic()
    done = cli("report", "--out", str(unwritable / "report"), cwd=tmp_path)
    assert done.returncode == 2
    line = _one_error_line(done)
    assert "out_dir=" in line and "not writable" in line
    assert time.monotonic() - start < 30  # no study was computed


def test_unwritable_csv_is_found_before_any_work(tmp_path, unwritable):
    done = cli("simulate", "--controller", "pid", "--csv", str(unwritable / "run.csv"))
    assert done.returncode == 2
    assert "--csv=" in _one_error_line(done) and "not writable" in done.stderr
    assert done.stdout == ""  # nothing simulated, nothing printed


def test_csv_missing_directory_is_an_error(tmp_path):
    target = tmp_path / "missing" / "run.csv"
    done = cli("simulate", "--controller", "pid", "--csv", str(target))
    assert done.returncode == 2 and "does not exist" in _one_error_line(done)
    assert not target.parent.exists()


@pytest.mark.parametrize("umask", [0o022, 0o077])
def test_csv_mode_follows_the_umask(tmp_path, umask):
    target = tmp_path / "run.csv"
    done = subprocess.run(
        [sys.executable, "-m", "quadanalysis", "simulate", "--controller", "pid", "--csv",
         str(target), "--duration", "1"],
        capture_output=True, text=True, env=_env(), preexec_fn=lambda: os.umask(umask),
        timeout=120, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert target.stat().st_mode & 0o777 == 0o666 & ~umask


def test_csv_symlink_is_written_through(tmp_path):
    real = tmp_path / "runs" / "pid.csv"
    real.parent.mkdir()
    real.write_text("old\n")
    link = tmp_path / "latest.csv"
    link.symlink_to(real)
    assert main(["simulate", "--controller", "pid", "--csv", str(link), "--duration", "1"]) == 0
    assert link.is_symlink()
    assert real.read_text().startswith("t,z,z_dot,")


def test_csv_dash_writes_to_stdout(capsys):
    assert main(["simulate", "--controller", "pid", "--csv", "-", "--duration", "0.01"]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert lines[0].startswith("t,z,z_dot,") and len(lines) == 12
    assert main(["simulate", "--controller", "pid", "--csv", "-", "--json"]) == 2


# ============================================================================ 6. sensor faults

CONTROLLERS = {
    "pid": {},
    "smc": {"switching": "tanh"},
    "lqr": {},
    "mpc": {"constrain_thrust": True, "du_max": 2.0},
}
SAMPLES = [(0.0, -0.2), (-0.05, -0.3), (math.nan, -0.3), (-0.1, math.inf), (-0.15, -0.25),
           (-0.2, -0.2)]  # fmt: skip


def _feed(law, samples):
    law.reset()
    return [
        law.altitude_thrust(k * law.sample_time, z, z_dot, 0.0, 0.0, -1.0, 0.0, 0.0)
        for k, (z, z_dot) in enumerate(samples)
    ]


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_one_nan_measurement_is_held_and_counted(name):
    law = build_controller(name, P, None, **CONTROLLERS[name])
    twin = build_controller(name, P, None, **CONTROLLERS[name])
    faulty = _feed(law, SAMPLES)
    # what the law must do: see the last finite value of each component instead
    held = [(0.0, -0.2), (-0.05, -0.3), (-0.05, -0.3), (-0.1, -0.3), (-0.15, -0.25),
            (-0.2, -0.2)]  # fmt: skip
    expected = _feed(twin, held)
    assert all(math.isfinite(u) for u in faulty)
    np.testing.assert_allclose(faulty, expected, rtol=1e-9, atol=1e-9)
    assert law.measurement_faults == 2  # two samples had a non-finite component
    assert getattr(law, "solver_failures", 0) == 0
    law.reset()
    assert law.measurement_faults == 0


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_nan_before_any_valid_measurement_falls_back_to_the_reference(name):
    law = build_controller(name, P, None, **CONTROLLERS[name])
    twin = build_controller(name, P, None, **CONTROLLERS[name])
    law.reset()
    twin.reset()
    u = law.altitude_thrust(0.0, math.nan, math.nan, 0.0, 0.0, -1.0, 0.0, 0.0)
    assert u == twin.altitude_thrust(0.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0)
    assert law.measurement_faults == 1


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_nan_in_one_run_of_a_batch_leaves_the_others(name):
    law = build_controller(name, P, None, **CONTROLLERS[name])
    single = build_controller(name, P, None, **CONTROLLERS[name])
    law.reset(3)
    single.reset()
    held = None
    for k, (z, z_dot) in enumerate(SAMPLES[:4]):
        t = k * law.sample_time
        zs = np.array([z, -0.01 * k, -0.02 * k])
        zds = np.array([z_dot, -0.1, -0.2])
        u = law.altitude_thrust(t, zs, zds, 0.0, 0.0, -1.0, 0.0, 0.0)
        assert np.isfinite(u).all()
        held = single.altitude_thrust(t, z, z_dot, 0.0, 0.0, -1.0, 0.0, 0.0)
        assert u[0] == pytest.approx(held, rel=1e-9, abs=1e-9)
    np.testing.assert_array_equal(law.measurement_faults, [2, 0, 0])


class GlitchyPlant(HoverPlant):
    """The hover model whose altitude sensor reads NaN at one controller sample."""

    def __init__(self, params, fault_sample: int) -> None:
        super().__init__(params)
        self.fault_sample = fault_sample
        self.samples = 0

    def measure(self, x):
        # the engine measures once per controller sample, in order
        z, z_dot, phi, theta = super().measure(x)
        self.samples += 1
        if self.samples - 1 == self.fault_sample:
            z = math.nan
        return z, z_dot, phi, theta


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_one_nan_measurement_through_the_engine_is_not_divergence(name):
    law = build_controller(name, P, None, **CONTROLLERS[name])
    reference = Step(final=-1.0)
    clean = simulate(law, reference, 3.0, saturate=True)
    plant = GlitchyPlant(P, round(1.0 / law.sample_time))
    faulty = simulate(law, reference, 3.0, plant=plant, saturate=True)
    assert plant.samples > plant.fault_sample  # the glitch happened
    assert not faulty.diverged and math.isnan(faulty.divergence_time)
    assert faulty.measurement_faults == 1 and clean.measurement_faults == 0
    assert faulty.summary()["measurement_faults"] == 1
    # one held sample: the run recovers and stays with the clean one
    assert np.isfinite(faulty.z).all()
    assert np.max(np.abs(faulty.z - clean.z)) < 0.05
    assert abs(faulty.z[-1] - clean.z[-1]) < 0.01


def test_measurement_faults_in_json_and_results_records(capsys):
    assert main(["simulate", "--controller", "pid", "--json", "--duration", "0.5"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert payload["measurement_faults"] == 0
    schema = json.loads((ROOT / "quadanalysis/schema/results.schema.json").read_text())
    assert "measurement_faults" in json.dumps(schema)
    from quadanalysis.study import RunRecord

    assert RunRecord(status="ok", measurement_faults=3).to_dict()["measurement_faults"] == 3


# ============================================================================ 7. error lines


def _run(capfd, *args: str) -> tuple[int, str]:
    status = main(list(args))
    captured = capfd.readouterr()
    return status, captured.err


@pytest.mark.parametrize(
    ("config", "named"),
    [
        ("[vehicle]\nm = 1e308\n", "[vehicle] m=1e+308"),
        ("[vehicle]\nm = 1e-300\n", "[vehicle] m=1e-300"),
        ("[vehicle]\nm = 100000000000000000000000000000000000000000\n", "[vehicle] m="),
        ("[vehicle]\nIxx = 1e-200\n", "[vehicle] Ixx=1e-200"),
        ("[vehicle]\nU1_max = 1e300\n", "[vehicle] U1_max=1e+300"),
        ("[mpc]\nNp = 9223372036854775807\n", "[mpc] Np=9223372036854775807"),
        ("[pid]\nKp = 1e308\n", "[pid] Kp=1e+308"),
        ("[mpc]\ndt = 1e300\n", "[mpc] dt=1e+300"),
        ("[simulation]\nplant_step = 5e-324\n", "[simulation] plant_step=5e-324"),
    ],
)
def test_every_command_names_the_right_field_in_one_line(capfd, tmp_path, config, named):
    path = tmp_path / "c.toml"
    path.write_text(config)
    lines = set()
    for command in (["simulate", "--controller", "pid"], ["stability"], ["robustness"],
                    ["report", "--out", str(tmp_path / "out")]):  # fmt: skip
        status, err = _run(capfd, *command, "--config", str(path))
        assert status == 2, err
        assert len(err.splitlines()) == 1 and named in err, err
        lines.add(err)
    assert len(lines) == 1  # the same line from every command
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("config", "named"),
    [
        ("[pid]\nKp = 1.0\nKi = 5.0\nKd = 1.0\n", "[pid] Kp=1.0, Ki=5.0, Kd=1.0"),
        ("[pid]\nKi = 0.0\n", "[pid] Ki=0.0"),
        ("[vehicle]\nm = 50.0\n", "[vehicle] m=50.0"),
    ],
)
def test_gains_without_stability_bounds_are_refused_by_the_studies_that_sweep_them(
    capfd, tmp_path, config, named
):
    path = tmp_path / "c.toml"
    path.write_text(config)
    lines = set()
    for command in (["robustness"], ["report", "--out", str(tmp_path / "out")]):
        status, err = _run(capfd, *command, "--config", str(path))
        assert status == 2 and len(err.splitlines()) == 1 and named in err, err
        assert "stability_check = false" in err
        lines.add(err)
    assert len(lines) == 1 and not (tmp_path / "out").exists()
    # a simulation of these gains is a legitimate question (it diverges or not): it runs
    status, err = _run(capfd, "simulate", "--controller", "pid", "--config", str(path),
                       "--duration", "2")  # fmt: skip
    assert status in (0, 1) and err == ""
    # and the library's campaign gives the same line
    from quadanalysis.robustness import run_campaign
    from quadanalysis.settings import load_settings

    with pytest.raises(ValueError) as caught:
        run_campaign(load_settings(path), samples=1)
    assert f"quadanalysis: error: {caught.value}\n" in lines


def test_deeply_nested_value_names_its_key(capfd, tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[pid]\nKp = " + "[" * 5000 + "]" * 5000 + "\n")
    status, err = _run(capfd, "simulate", "--controller", "pid", "--config", str(path))
    assert status == 2 and err.splitlines() == [
        "quadanalysis: error: config key [pid] Kp is nested too deeply"
    ]


def test_byte_order_mark_is_named(capfd, tmp_path):
    path = tmp_path / "c.toml"
    path.write_bytes(b"\xef\xbb\xbf[pid]\nKp = 1.0\n")
    status, err = _run(capfd, "stability", "--config", str(path))
    assert status == 2 and len(err.splitlines()) == 1 and "byte-order mark" in err


@pytest.mark.parametrize("value", ["abc", "1e9", "-5", "99999999999999999999", " 12 x"])
def test_invalid_source_date_epoch_is_named(capfd, monkeypatch, tmp_path, value):
    monkeypatch.setenv("SOURCE_DATE_EPOCH", value)
    status, err = _run(capfd, "report", "--out", str(tmp_path / "out"))
    assert status == 2 and len(err.splitlines()) == 1
    assert "SOURCE_DATE_EPOCH=" in err and not (tmp_path / "out").exists()


@pytest.mark.parametrize("value", ["", "  "])
def test_blank_source_date_epoch_is_unset(value):
    # numpy.f2py (imported under scipy by the MPC's settings) fails on a blank value
    env = {**_env(), "SOURCE_DATE_EPOCH": value}
    done = cli("simulate", "--controller", "mpc", "--json", env=env)
    assert done.returncode == 0 and done.stderr == "", done.stderr
    assert json.loads(done.stdout)["controller"] == "mpc"


def test_unstable_pid_gains_with_robustness_give_one_line_no_warnings(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[pid]\nKp = 0.1\nKi = 5.0\nKd = 0.1\n")
    done = cli("robustness", "--samples", "5", "--config", str(path))
    assert done.returncode == 2
    line = _one_error_line(done)
    assert "[pid] Kp=0.1, Ki=5.0, Kd=0.1" in line and "stability_check" in line
    # and with the sweeps off, the same gains run
    path.write_text("[pid]\nKp = 0.1\nKi = 5.0\nKd = 0.1\n[robustness]\nstability_check = false\n"
                    "sweep_points = 2\ncoupled_tilts_deg = [10.0]\n")  # fmt: skip
    done = cli("robustness", "--samples", "2", "--json", "--config", str(path))
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""


def test_warnings_never_join_an_error_or_quiet_output(capfd, monkeypatch):
    from quadanalysis import cli as cli_module
    from quadanalysis.cli import UsageError

    def warns_then_fails(args):
        warnings.warn("overflow encountered in multiply", RuntimeWarning, stacklevel=1)
        raise UsageError("--thing=1 is invalid")

    def warns_then_prints(args):
        warnings.warn("Glyph 8722 missing", UserWarning, stacklevel=1)
        print("{}")
        return 0

    monkeypatch.setitem(cli_module._COMMANDS, "stability", warns_then_fails)
    status, err = _run(capfd, "stability")
    assert status == 2 and err.splitlines() == ["quadanalysis: error: --thing=1 is invalid"]
    monkeypatch.setitem(cli_module._COMMANDS, "stability", warns_then_prints)
    status, err = _run(capfd, "stability", "--json")
    assert status == 0 and err == ""
    status, err = _run(capfd, "stability")
    assert status == 0
    assert err.splitlines() == ["quadanalysis: warning: UserWarning: Glyph 8722 missing"]


def test_no_lapack_or_numpy_output_for_extreme_vehicles(capfd, tmp_path):
    # the MPC's matrices at m = 1e-300 made LAPACK print to the terminal directly
    path = tmp_path / "c.toml"
    for m in ("1e-300", "5e-324", "1e-4", "2e4"):
        path.write_text(f"[vehicle]\nm = {m}\n")
        status, err = _run(capfd, "stability", "--config", str(path))
        assert status == 2 and len(err.splitlines()) == 1 and "[vehicle] m=" in err
    for m in ("1e-3", "1e4"):  # the ends of the range load without a word
        path.write_text(f"[vehicle]\nm = {m}\n")
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            from quadanalysis.settings import load_settings

            load_settings(path)
        captured = capfd.readouterr()
        assert captured.out == "" and captured.err == ""


# ============================================================================ 8. pipes


@pytest.mark.parametrize(
    "args",
    [["simulate", "--controller", "pid", "--csv", "-"], ["stability"],
     ["simulate", "--controller", "smc", "--duration", "1"]],
)  # fmt: skip
def test_a_closed_pipe_ends_quietly(args):
    process = subprocess.Popen(
        [sys.executable, "-m", "quadanalysis", *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=_env(),
    )  # fmt: skip
    first = process.stdout.readline()
    process.stdout.close()  # what `| head -1` does after its line
    status = process.wait(timeout=120)
    err = process.stderr.read().decode()
    process.stderr.close()
    assert first
    assert err == ""
    assert status in (0, 141)  # 141 when the write hit the closed pipe


def test_head_in_a_shell_pipeline_is_quiet(tmp_path):
    command = f"{sys.executable} -m quadanalysis simulate --controller pid --csv - | head -n 2"
    done = subprocess.run(command, shell=True, capture_output=True, text=True, env=_env(),
                          timeout=120, check=False)  # fmt: skip
    assert done.returncode == 0 and done.stderr == ""
    assert done.stdout.splitlines()[0].startswith("t,z,")
