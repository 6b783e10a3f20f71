"""Checkpoints (issue 14): atomic chunk files, resume after SIGKILL to the identical result,
refusal of another campaign's directory, and the report reading a finished campaign."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from quadanalysis.config import ConfigError, parse_config
from quadanalysis.robustness import run_campaign
from quadanalysis.robustness.checkpoint import (
    CheckpointError,
    CheckpointStore,
    MemoryStore,
    report_campaign,
)
from quadanalysis.robustness.chunks import CampaignPlan, run_chunk
from quadanalysis.simulate import dumps_strict

TEXT = (
    "[robustness]\nduration = 1.5\ngust_start = 0.5\ngust_period = 0.5\nsweep_points = 2\n"
    "stability_check = false\ncoupled_duration = 1.0\ncoupled_tilts_deg = [20.0]\n"
)
SMALL = parse_config(TEXT)
CONTROLLERS = ("pid", "smc")


def stripped(campaign: dict) -> str:
    return dumps_strict({k: v for k, v in campaign.items() if k != "timings"})


def test_store_round_trip_and_no_temporaries(tmp_path: Path) -> None:
    plan = CampaignPlan(SMALL, 5, CONTROLLERS, 2)
    memory, disk = MemoryStore(plan), CheckpointStore(plan, tmp_path / "ck")
    for chunk in plan.chunks():
        result = run_chunk(SMALL, CONTROLLERS, chunk.start, chunk.stop, chunk.index)
        memory.put_chunk(result)
        disk.put_chunk(result)
    disk.put_part("sweeps", {"a": [1.5, None]})
    again = CheckpointStore(plan, tmp_path / "ck")
    assert again.done_chunks() == {0, 1, 2} and again.completed_draws() == 5
    assert again.resumed_draws == 5 and again.parts() == {"sweeps": {"a": [1.5, None]}}
    for key in ("pid.settling_time", "smc.success", "draws.motor_lag", "pid.solver_failures"):
        column = again.column(key)
        np.testing.assert_array_equal(column, memory.column(key))
        assert column.dtype == memory.column(key).dtype and column.shape == (5,)
    names = sorted(p.name for p in (tmp_path / "ck").rglob("*"))
    assert not [n for n in names if n.endswith(".tmp")]
    assert "manifest.json" in names and "chunk-0000002.npz" in names


def test_a_stale_temporary_is_removed_and_a_resume_keeps_the_chunk_size(tmp_path: Path) -> None:
    plan = CampaignPlan(SMALL, 6, CONTROLLERS, 2)
    CheckpointStore(plan, tmp_path)
    stale = tmp_path / "chunks" / ".chunk-0000000.npz.abc.tmp"
    stale.write_bytes(b"half a file")
    resumed = CheckpointStore(CampaignPlan(SMALL, 6, CONTROLLERS, 5), tmp_path)
    assert not stale.exists() and resumed.done_chunks() == set()
    assert resumed.chunk_size == 2  # the checkpoint's chunks, whatever this run would pick


def test_another_campaigns_directory_is_refused(tmp_path: Path) -> None:
    CheckpointStore(CampaignPlan(SMALL, 6, CONTROLLERS, 2), tmp_path / "ck")
    other = parse_config(TEXT + "seed = 5\n")
    with pytest.raises(CheckpointError, match=r"--checkpoint=.* holds another campaign \(settings"):
        CheckpointStore(CampaignPlan(other, 6, CONTROLLERS, 2), tmp_path / "ck")
    with pytest.raises(CheckpointError, match=r"another campaign \(draws 6; this one has 7\)"):
        CheckpointStore(CampaignPlan(SMALL, 7, CONTROLLERS, 2), tmp_path / "ck")
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "x.txt").write_text("mine")
    with pytest.raises(CheckpointError, match="is not empty and has no manifest.json"):
        CheckpointStore(CampaignPlan(SMALL, 6, CONTROLLERS, 2), tmp_path / "notes")
    (tmp_path / "file").write_text("")
    with pytest.raises(CheckpointError, match="it is not a directory"):
        CheckpointStore(CampaignPlan(SMALL, 6, CONTROLLERS, 2), tmp_path / "file")


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "quadanalysis", *args]


def test_a_different_config_on_a_checkpoint_exits_2(tmp_path: Path) -> None:
    run_campaign(SMALL, 3, chunk_size=3, checkpoint=str(tmp_path / "ck"))
    config = tmp_path / "a.toml"
    config.write_text(TEXT + "seed = 9\n")
    args = ["robustness", "--samples", "3", "--config", str(config), "--json"]
    second = subprocess.run(cli(*args, "--checkpoint", str(tmp_path / "ck")),
                            capture_output=True, text=True, timeout=300)  # fmt: skip
    assert second.returncode == 2 and second.stdout == ""
    assert second.stderr.count("\n") == 1
    assert "holds another campaign (settings hash" in second.stderr
    assert "Traceback" not in second.stderr


def test_sigkill_mid_campaign_then_resume_gives_the_identical_result(tmp_path: Path) -> None:
    """A real campaign process (two worker processes) killed with SIGKILL once some chunks are
    on disk; the same command then finishes it, to the uninterrupted campaign's result."""
    config = tmp_path / "c.toml"
    config.write_text(TEXT)
    samples, size = 24, 2
    args = ["robustness", "--config", str(config), "--samples", str(samples), "--json",
            "--chunk-size", str(size), "--workers", "2"]  # fmt: skip
    ck = tmp_path / "ck"
    process = subprocess.Popen(
        cli(*args, "--checkpoint", str(ck)),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    deadline = time.monotonic() + 240
    try:
        while time.monotonic() < deadline:
            done = len(list((ck / "chunks").glob("chunk-*.npz"))) if ck.exists() else 0
            if done >= 2 or process.poll() is not None:
                break
            time.sleep(0.05)
    finally:
        os.killpg(process.pid, signal.SIGKILL)  # the campaign and its worker processes
        process.wait()
    assert process.returncode == -signal.SIGKILL, "the campaign ended before it was killed"
    kept = len(list((ck / "chunks").glob("chunk-*.npz")))
    assert 2 <= kept < samples // size and not (ck / "campaign.json").exists()

    resumed = subprocess.run(cli(*args, "--checkpoint", str(ck)), capture_output=True,
                             text=True, timeout=600)  # fmt: skip
    assert resumed.returncode == 0, resumed.stderr
    # the uninterrupted campaign, here in this process (the result is the same on any executor)
    a, b = json.loads(resumed.stdout), run_campaign(SMALL, samples, chunk_size=size)
    assert a["timings"]["executor"]["resumed_draws"] >= kept * size
    assert stripped(a) == stripped(b)
    assert dumps_strict(json.loads((ck / "campaign.json").read_text())) == stripped(b)


def test_the_report_reads_a_finished_campaign_from_its_checkpoint(tmp_path: Path) -> None:
    ck = tmp_path / "ck"
    campaign = run_campaign(SMALL, 4, chunk_size=2, checkpoint=str(ck))
    config = tmp_path / "report.toml"
    config.write_text(TEXT + '[report]\ncampaign = "ck"\n')  # relative to the config file
    from quadanalysis.settings import load_settings

    settings = load_settings(config)
    assert settings.report.campaign == str(ck.resolve())
    assert stripped(report_campaign(settings)) == stripped(campaign)
    # other settings than the campaign's: refused, saying why
    other = tmp_path / "other.toml"
    other.write_text(TEXT + "seed = 3\n" + f'[report]\ncampaign = "{ck}"\n')
    with pytest.raises(CheckpointError, match="was computed with other settings"):
        report_campaign(load_settings(other))


def test_the_study_uses_the_stored_campaign(tmp_path: Path, monkeypatch) -> None:
    """run_study takes the robustness data from [report] campaign instead of computing it."""
    import quadanalysis.study as study

    ck = tmp_path / "ck"
    campaign = run_campaign(SMALL, 3, chunk_size=3, checkpoint=str(ck))
    settings = parse_config(TEXT + f'[report]\ncampaign = "{ck}"\ncrosscheck = false\n')

    def computed(*_args, **_kwargs):
        raise AssertionError("the campaign was recomputed")

    monkeypatch.setattr(study, "robustness_job", computed)
    monkeypatch.setattr(study, "robustness_part_job", computed)
    result = study.run_study(settings)
    assert result.sections["robustness"]["status"] == "ok"
    assert dumps_strict(result.robustness) == dumps_strict(
        {k: v for k, v in campaign.items() if k not in ("timings", "draws")}
    )


@pytest.mark.parametrize(
    "value, message",
    [
        ('""', "must be the checkpoint directory of a finished campaign"),
        ("3", "must be the checkpoint directory of a finished campaign"),
        ('"nowhere"', "holds no finished campaign (no campaign.json"),
    ],
)
def test_report_campaign_key_is_validated(value: str, message: str) -> None:
    with pytest.raises(ConfigError, match=r"config key \[report\] campaign=") as error:
        parse_config(f"[report]\ncampaign = {value}\n")
    assert message in str(error.value)
