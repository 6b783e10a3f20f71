"""Executors (issue 14): the same campaign in this process, on local processes and on Dask;
failing chunks reported while the rest go on; Dask missing exits 2."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from quadanalysis.config import parse_config
from quadanalysis.robustness import run_campaign
from quadanalysis.robustness.chunks import run_chunk
from quadanalysis.robustness.executors import (
    DASK_EXTRA,
    ExecutorError,
    InProcess,
    LocalProcesses,
    Task,
    TaskFailure,
    dask_available,
    make_executor,
)
from quadanalysis.simulate import dumps_strict

SMALL = parse_config(
    "[robustness]\nduration = 1.5\ngust_start = 0.5\ngust_period = 0.5\nsweep_points = 2\n"
    "stability_check = false\ncoupled_duration = 1.0\ncoupled_tilts_deg = [20.0]\n"
)


def without_timings(campaign: dict) -> str:
    return dumps_strict({k: v for k, v in campaign.items() if k != "timings"})


#: Draw whose chunk :func:`failing_chunk` makes fail.
BROKEN_DRAW = 4


def failing_chunk(settings, controllers, start, stop, index=0):
    """:func:`run_chunk`, except that the chunk holding draw BROKEN_DRAW raises."""
    if start <= BROKEN_DRAW < stop:
        raise ValueError(f"injected failure in draws {start}-{stop - 1}")
    return run_chunk(settings, controllers, start, stop, index)


def square(x: int) -> int:
    if x == 3:
        raise ZeroDivisionError("three")
    return x * x


@pytest.fixture(scope="module")
def in_process() -> dict:
    return run_campaign(SMALL, 10, workers=1, chunk_size=3)


def test_two_local_processes_give_the_in_process_campaign(in_process: dict) -> None:
    parallel = run_campaign(SMALL, 10, workers=2, chunk_size=3)
    assert parallel["timings"]["executor"]["kind"] == "processes"
    assert parallel["timings"]["executor"]["workers"] == 2
    assert in_process["timings"]["executor"]["kind"] == "in-process"
    assert without_timings(parallel) == without_timings(in_process)


@pytest.mark.skipif(not dask_available(), reason="needs the optional extra distributed")
def test_a_dask_local_cluster_gives_the_in_process_campaign(in_process: dict) -> None:
    dask = run_campaign(SMALL, 10, scheduler="local", workers=2, chunk_size=4)
    executor = dask["timings"]["executor"]
    assert (executor["kind"], executor["workers"], executor["chunks"]) == ("dask", 2, 3)
    assert without_timings(dask) == without_timings(in_process)


@pytest.mark.parametrize("workers", [1, 2])
def test_a_failing_chunk_is_reported_and_the_others_are_kept(
    workers: int, in_process: dict, monkeypatch: pytest.MonkeyPatch, tmp_path
) -> None:
    import quadanalysis.robustness.summary as summary

    monkeypatch.setattr(summary, "run_chunk", failing_chunk)
    checkpoint = tmp_path / "ck"
    broken = run_campaign(SMALL, 10, workers=workers, chunk_size=3, checkpoint=str(checkpoint))
    assert broken["failures"] == [
        {"draws": [3, 5], "error": broken["failures"][0]["error"]},
    ]
    assert broken["failures"][0]["error"].startswith("ValueError: injected failure in draws 3-5")
    assert broken["completed_samples"] == 7
    assert broken["summary"]["pid"]["samples"] == 7
    assert "sweeps" in broken and "coupled" in broken  # the fixed parts went on too
    assert not (checkpoint / "campaign.json").exists()  # not finished
    assert len(list((checkpoint / "chunks").iterdir())) == 3
    # the other chunks were kept: fixed, the same command computes only the failed one
    monkeypatch.setattr(summary, "run_chunk", run_chunk)
    fixed = run_campaign(SMALL, 10, workers=1, chunk_size=3, checkpoint=str(checkpoint))
    assert fixed["timings"]["executor"]["resumed_draws"] == 7
    assert fixed["failures"] == []
    assert without_timings(fixed) == without_timings(in_process)
    assert (checkpoint / "campaign.json").exists()


@pytest.mark.parametrize("executor", [InProcess, lambda: LocalProcesses(2)])
def test_executors_yield_every_outcome_and_failures_as_such(executor) -> None:
    with executor() as ex:
        outcomes = dict(ex.run([Task(i, square, (i,)) for i in range(6)]))
    assert {k: v for k, v in outcomes.items() if k != 3} == {0: 0, 1: 1, 2: 4, 4: 16, 5: 25}
    assert isinstance(outcomes[3], TaskFailure)
    assert outcomes[3].error.startswith("ZeroDivisionError: three")


def test_executor_choice() -> None:
    assert isinstance(make_executor(1000), InProcess)  # small campaigns stay in this process
    assert isinstance(make_executor(10**6, workers=1), InProcess)
    with make_executor(10, workers=3) as ex:
        assert isinstance(ex, LocalProcesses) and ex.workers == 3
    with pytest.raises(ExecutorError, match=r"--scheduler='http://h' is invalid"):
        make_executor(10, scheduler="http://h")
    with pytest.raises(ExecutorError, match=r"--workers=0 is invalid"):
        make_executor(10, workers=0)


def run_cli(*args: str, block_dask: bool = False) -> subprocess.CompletedProcess:
    code = (
        "import sys; sys.modules['distributed'] = None\n" if block_dask else ""
    ) + "import sys\nfrom quadanalysis.cli import main\nsys.exit(main(sys.argv[1:]))\n"
    env = {**os.environ, "PYTHONHASHSEED": "0"}
    return subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, env=env, timeout=300
    )


def test_scheduler_without_the_extra_exits_2_naming_it(tmp_path) -> None:
    done = run_cli("robustness", "--samples", "2", "--scheduler", "local", block_dask=True)
    assert done.returncode == 2 and done.stdout == ""
    lines = done.stderr.strip().splitlines()
    assert lines == [f"quadanalysis: error: --scheduler=local needs Dask: install {DASK_EXTRA}"]
    config = tmp_path / "c.toml"
    config.write_text('[robustness]\nscheduler = "tcp://127.0.0.1:8786"\n')
    done = run_cli("robustness", "--config", str(config), "--samples", "2", block_dask=True)
    assert done.returncode == 2
    assert done.stderr.strip() == (
        "quadanalysis: error: config key [robustness] scheduler=tcp://127.0.0.1:8786 needs "
        f"Dask: install {DASK_EXTRA}"
    )


@pytest.mark.parametrize(
    "args, message",
    [
        (["--workers", "0"], "argument --workers: '0' is invalid: must be an integer >= 1"),
        (
            ["--workers", "2", "--scheduler", "tcp://127.0.0.1:8786"],
            "--workers=2 does not apply to --scheduler=tcp://127.0.0.1:8786",
        ),
        (["--scheduler", "http://x"], "--scheduler='http://x' is invalid: must be \"local\""),
        (["--chunk-size", "x"], "argument --chunk-size: 'x' is invalid: must be an integer >= 1"),
    ],
)
def test_bad_execution_flags_exit_2_with_one_line(args: list[str], message: str) -> None:
    done = run_cli("robustness", "--samples", "2", *args)
    assert done.returncode == 2, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and message in done.stderr
    assert "Traceback" not in done.stderr
