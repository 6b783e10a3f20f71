"""Publishing (quadanalysis.publish): whole-directory swaps, stale and foreign files, probes,
single output files. Direct and fast: no report is computed here (see test_faults.py for the
real command under signals)."""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path

import pytest

from quadanalysis import publish
from quadanalysis.publish import MANIFEST, OutputDirectory, check_output_file, write_output_file

BOTH = {"figures/a.svg": b"<svg/>", "figures/a.png": b"png", "results.json": b"{}",
        "report.pdf": b"%PDF", "report.html": b"<html>old</html>"}  # fmt: skip
HTML = {"figures/b.svg": b"<svg>b</svg>", "figures/b.png": b"pngb", "results.json": b"{\"n\":2}",
        "report.html": b"<html>new</html>"}  # fmt: skip


def _publish(out: Path, files: dict[str, bytes]) -> list[Path]:
    target = OutputDirectory(out)
    with target.staging() as stage:
        return stage.publish(files)


def _tree(root: Path) -> dict[str, bytes]:
    return {
        p.relative_to(root).as_posix(): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name != MANIFEST
    }


def _leftovers(parent: Path, name: str) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if p.name.startswith(f".{name}."))


def test_publish_writes_the_files_and_a_manifest(tmp_path):
    out = tmp_path / "out"
    published = _publish(out, BOTH)
    assert published == [out / name for name in BOTH]
    assert _tree(out) == BOTH
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["files"] == sorted(BOTH)
    assert _leftovers(tmp_path, "out") == []


def test_stale_files_of_an_earlier_build_are_gone(tmp_path):
    # --format html over an older --format both: no report.pdf, no figure of the old build
    out = tmp_path / "out"
    _publish(out, BOTH)
    _publish(out, HTML)
    assert _tree(out) == HTML
    assert not (out / "report.pdf").exists()


def test_files_no_build_wrote_are_kept(tmp_path):
    out = tmp_path / "out"
    _publish(out, BOTH)
    (out / ".gitkeep").write_bytes(b"")
    (out / "notes").mkdir()
    (out / "notes" / "mine.txt").write_bytes(b"keep me")
    (out / "figures" / "hand-drawn.png").write_bytes(b"mine")
    (out / "empty-dir").mkdir()
    os.symlink("notes/mine.txt", out / "link")
    _publish(out, HTML)
    tree = _tree(out)
    assert tree["notes/mine.txt"] == b"keep me"
    assert tree["figures/hand-drawn.png"] == b"mine"
    assert tree[".gitkeep"] == b""
    assert (out / "empty-dir").is_dir()
    assert os.readlink(out / "link") == "notes/mine.txt"
    assert {k: v for k, v in tree.items() if k in HTML} == HTML
    assert not (out / "report.pdf").exists() and not (out / "figures" / "a.svg").exists()
    # and again: a kept file stays kept over any number of builds
    _publish(out, BOTH)
    assert _tree(out)["notes/mine.txt"] == b"keep me"


def test_a_directory_without_manifest_is_read_by_our_file_names(tmp_path):
    # a report written before manifests existed
    out = tmp_path / "out"
    (out / "figures").mkdir(parents=True)
    (out / "report.pdf").write_bytes(b"old pdf")
    (out / "figures" / "fig3.svg").write_bytes(b"old")
    (out / "README.txt").write_bytes(b"theirs")
    _publish(out, HTML)
    tree = _tree(out)
    assert "report.pdf" not in tree and "figures/fig3.svg" not in tree
    assert tree["README.txt"] == b"theirs"


def test_a_name_of_ours_replaces_a_file_of_that_name(tmp_path):
    out = tmp_path / "out"
    _publish(out, HTML)
    (out / "report.pdf").write_bytes(b"dropped here by hand")
    _publish(out, BOTH)
    assert (out / "report.pdf").read_bytes() == BOTH["report.pdf"]


def test_interrupt_while_staging_leaves_the_old_report(tmp_path, monkeypatch):
    out = tmp_path / "out"
    _publish(out, BOTH)
    before = _tree(out)
    calls = {"n": 0}
    original = publish._write_file

    def interrupted(path, data):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        original(path, data)

    monkeypatch.setattr(publish, "_write_file", interrupted)
    with pytest.raises(KeyboardInterrupt):
        _publish(out, HTML)
    assert _tree(out) == before
    assert _leftovers(tmp_path, "out") == []


@pytest.mark.parametrize("exchange", [True, False])
def test_interrupt_right_after_the_swap_leaves_the_new_report(tmp_path, monkeypatch, exchange):
    out = tmp_path / "out"
    _publish(out, BOTH)
    if not exchange:  # the two-rename path of systems without renameat2
        monkeypatch.setattr(publish, "_exchange", lambda a, b: False)

    def pause(point):
        if point == "after-swap":
            raise KeyboardInterrupt

    monkeypatch.setattr(publish, "test_pause", pause)
    with pytest.raises(KeyboardInterrupt):
        _publish(out, HTML)
    assert _tree(out) == HTML
    assert _leftovers(tmp_path, "out") == []


def test_a_failed_second_rename_puts_the_old_report_back(tmp_path, monkeypatch):
    out = tmp_path / "out"
    _publish(out, BOTH)
    monkeypatch.setattr(publish, "_exchange", lambda a, b: False)
    real_rename = os.rename

    def failing(src, dst):
        if ".build-" in os.fspath(src) and os.fspath(dst) == os.fspath(out):
            raise OSError(28, "No space left on device")
        real_rename(src, dst)

    monkeypatch.setattr(publish.os, "rename", failing)
    with pytest.raises(OSError):
        _publish(out, HTML)
    assert _tree(out) == _tree_of(BOTH)
    assert _leftovers(tmp_path, "out") == []


def _tree_of(files: dict[str, bytes]) -> dict[str, bytes]:
    return dict(sorted(files.items()))


def test_abandoned_staging_of_a_dead_process_is_removed(tmp_path):
    out = tmp_path / "out"
    _publish(out, BOTH)
    dead = 2**22 + 12345  # above pid_max of a default Linux: no such process
    (tmp_path / f".out.build-{dead}-abc").mkdir()
    (tmp_path / f".out.build-{dead}-abc" / "x").write_bytes(b"half")
    alive = tmp_path / f".out.build-{os.getpid()}-keep"
    alive.mkdir()
    _publish(out, HTML)
    assert _leftovers(tmp_path, "out") == [alive.name]


def test_a_swap_cut_in_half_is_undone_by_the_next_build(tmp_path):
    # killed (SIGKILL) between the two renames of the fallback path
    out = tmp_path / "out"
    _publish(out, BOTH)
    dead = 2**22 + 54321
    os.rename(out, tmp_path / f".out.old-{dead}-xyz")
    OutputDirectory(out).staging().__enter__()  # only the recovery and the probe
    assert _tree(out) == _tree_of(BOTH)


def test_modes_follow_the_umask(tmp_path):
    old = os.umask(0o027)
    try:
        out = tmp_path / "out"
        _publish(out, BOTH)
    finally:
        os.umask(old)
    assert stat.S_IMODE((out / "report.html").stat().st_mode) == 0o640
    assert stat.S_IMODE((out / "figures").stat().st_mode) == 0o750
    assert stat.S_IMODE(out.stat().st_mode) == 0o750
    os.chmod(out, 0o705)  # an existing directory keeps its mode
    _publish(out, HTML)
    assert stat.S_IMODE(out.stat().st_mode) == 0o705


def test_a_symlinked_output_directory_is_followed(tmp_path):
    real = tmp_path / "real"
    real.mkdir()
    (tmp_path / "link").symlink_to(real)
    _publish(tmp_path / "link", BOTH)
    assert (tmp_path / "link").is_symlink()
    assert _tree(real) == _tree_of(BOTH)


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda p: p.write_text("x"), "not a directory"),
        (lambda p: p.symlink_to(p.parent / "nowhere"), "broken symbolic link"),
        (lambda p: (p.mkdir(), (p / "figures").write_text("x")), "'figures' is not a directory"),
    ],
)
def test_unusable_output_directories_are_refused_before_any_work(tmp_path, make, message):
    out = tmp_path / "out"
    make(out)
    with pytest.raises(ValueError, match=message) as caught:
        OutputDirectory(out)
    assert "\n" not in str(caught.value) and "out_dir=" in str(caught.value)


def test_the_current_directory_is_refused(tmp_path, monkeypatch):
    (tmp_path / "sub").mkdir()
    monkeypatch.chdir(tmp_path / "sub")
    for target in (".", "..", str(tmp_path)):
        with pytest.raises(ValueError, match="current directory"):
            OutputDirectory(target)


def test_a_directory_full_of_other_files_is_refused(tmp_path, monkeypatch):
    monkeypatch.setattr(publish, "MAX_FOREIGN_ENTRIES", 3)
    out = tmp_path / "out"
    out.mkdir()
    for i in range(4):
        (out / f"f{i}").write_text("x")
    with pytest.raises(ValueError, match="4 entries that no report build wrote"):
        OutputDirectory(out)


def test_the_probe_really_creates_a_file(tmp_path, monkeypatch):
    # os.access says yes to root: the staging directory must really be made
    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(publish.os, "access", lambda *a, **k: True)
    monkeypatch.setattr(publish.tempfile, "mkdtemp", refuse)
    monkeypatch.setattr(publish.tempfile, "mkstemp", refuse)
    with pytest.raises(ValueError, match="not writable"):
        OutputDirectory(tmp_path / "out").staging().__enter__()
    with pytest.raises(ValueError, match="not writable"):
        check_output_file("--csv", tmp_path / "run.csv")


# ----------------------------------------------------------------------------- single files


def test_output_file_needs_an_existing_directory(tmp_path):
    with pytest.raises(ValueError, match="does not exist") as caught:
        check_output_file("--csv", tmp_path / "missing" / "run.csv")
    assert "--csv=" in str(caught.value)
    assert not (tmp_path / "missing").exists()
    with pytest.raises(ValueError, match="is a directory"):
        check_output_file("--csv", tmp_path)


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_output_file_mode_follows_the_umask(tmp_path, umask):
    old = os.umask(umask)
    try:
        path = write_output_file("--csv", tmp_path / "run.csv", b"a,b\n")
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.csv"]  # no temporary left


def test_an_existing_file_keeps_its_mode(tmp_path):
    path = tmp_path / "run.csv"
    path.write_text("old")
    os.chmod(path, 0o600)
    write_output_file("--csv", path, b"new")
    assert path.read_bytes() == b"new" and stat.S_IMODE(path.stat().st_mode) == 0o600


def test_a_symlink_is_written_through(tmp_path):
    (tmp_path / "data").mkdir()
    target = tmp_path / "data" / "run.csv"
    target.write_text("old")
    link = tmp_path / "latest.csv"
    link.symlink_to(target)
    write_output_file("--csv", link, b"new")
    assert link.is_symlink() and os.readlink(link) == str(target)
    assert target.read_bytes() == b"new"
    # a dangling link creates its target
    dangling = tmp_path / "next.csv"
    dangling.symlink_to(tmp_path / "data" / "next-real.csv")
    write_output_file("--csv", dangling, b"x")
    assert dangling.is_symlink() and (tmp_path / "data" / "next-real.csv").read_bytes() == b"x"


def test_a_special_file_is_written_directly(tmp_path):
    write_output_file("--csv", os.devnull, b"discarded")
    assert Path(os.devnull).exists() and not Path(os.devnull).is_file()
    check_output_file("--csv", os.devnull)


@pytest.mark.parametrize(
    ("patch", "message"),
    [("_immutable", "immutable or append-only"), ("ismount", "mount point")],
)
def test_an_output_directory_that_cannot_be_renamed_is_refused(tmp_path, monkeypatch, patch,
                                                                message):  # fmt: skip
    out = tmp_path / "out"
    out.mkdir()
    if patch == "ismount":
        monkeypatch.setattr(publish.os.path, "ismount", lambda p: Path(p) == out)
    else:
        monkeypatch.setattr(publish, "_immutable", lambda p: Path(p) == out)
    with pytest.raises(ValueError, match=message):
        OutputDirectory(out)


def test_immutable_flag_is_read(tmp_path):
    import shutil as _shutil
    import subprocess

    directory = tmp_path / "frozen"
    directory.mkdir()
    assert not publish._immutable(directory)
    chattr = _shutil.which("chattr")
    if not chattr or subprocess.run([chattr, "+i", str(directory)]).returncode != 0:
        pytest.skip("chattr +i is not available here")
    try:
        assert publish._immutable(directory)
        with pytest.raises(ValueError, match="immutable"):
            OutputDirectory(directory)
    finally:
        subprocess.run([chattr, "-i", str(directory)])


def test_an_interrupt_lost_before_the_swap_leaves_the_old_report(tmp_path, monkeypatch):
    """A signal whose exception was dropped (raised in a finalizer) still stops the swap."""
    from quadanalysis.interrupts import Interrupted, _Handler

    out = tmp_path / "out"
    _publish(out, BOTH)
    before = _tree(out)
    handler = _Handler()
    handler.received.append(15)  # noted, its exception lost on the way
    monkeypatch.setattr("quadanalysis.interrupts._active", handler)
    with pytest.raises(Interrupted):
        _publish(out, HTML)
    assert _tree(out) == before
    assert _leftovers(tmp_path, "out") == []
