"""Writing output: the report's directory, published whole, and single output files.

Report directory (:class:`OutputDirectory`)
-------------------------------------------
A build writes every file of the report into a *staging* directory beside the output
directory (``.<name>.build-<pid>-<random>`` in the same parent) and then swaps the two
directories in one step. The guarantee, for an interruption at any moment (an exception,
SIGINT, SIGTERM, a full disk):

* the output directory is either the complete previous report or the complete new one, never
  a mixture and never missing. On Linux the swap is one ``renameat2(RENAME_EXCHANGE)`` call;
  elsewhere (or on a file system without it) it is two renames with SIGINT, SIGTERM and SIGHUP
  blocked in between, undone if the second fails;
* the staging directory and the previous report are removed afterwards. A process killed with
  SIGKILL (which cannot be caught) may leave a ``.<name>.build-<pid>-*`` or
  ``.<name>.old-<pid>-*`` directory behind; the next build into the same directory removes
  those of processes that no longer run, and puts a previous report back if a swap was cut in
  half (fallback path only);
* the output directory holds the files of one build only: a file an earlier build wrote and
  this one does not (``report.pdf`` of a ``--format both`` build under a ``--format html``
  one, a figure that no longer exists) is gone;
* files that no build of ours wrote are kept, with their directories: each build lists the
  files it wrote in :data:`MANIFEST` (``.quadanalysis-files.json``), and everything else in the
  output directory is carried into the new one (hard links, or copies across devices), so a
  notes file or a ``.gitkeep`` survives every build. The names a build writes
  (``report.html``, ``report.pdf``, ``results.json``, ``figures/*.svg|png``) are its own: a
  file of that name is replaced by the new build's. A directory with no manifest (from before
  manifests) is read as holding exactly those names as ours.

The guarantee is against interruption of this process, not against power loss (the files are
not flushed to disk one by one; that would cost seconds on every build).

Before any work, :class:`OutputDirectory` checks the target and *creates the staging
directory*, which proves that the parent is writable whatever ``os.access`` says (as root it
says yes to everything). It refuses (``ValueError``, one line) an output path that is a file,
the current directory or one of its parents (the swap would move the directory the shell is
in), a directory with more than :data:`MAX_FOREIGN_ENTRIES` entries that are not ours (not a
report directory), and one whose ``figures`` is not a directory. A symbolic link to a
directory is followed: the report goes into the directory it points to and the link stays.

Single files (:func:`check_output_file`, :func:`write_output_file`)
-------------------------------------------------------------------
The conventions of ordinary Unix tools: the parent directory must exist (it is not created);
a new file gets mode ``0666 & ~umask``, an existing file keeps its mode; the content is
written to a temporary file in the same directory and renamed into place, so a reader never
sees half a file. A symbolic link is written *through*: the file it points to is replaced and
the link stays a link. An existing target that is not a regular file (a FIFO, a terminal,
``/dev/null``) is written directly. :func:`check_output_file` probes by creating and removing
a file in the target's directory before any work.

Test hook
---------
``QUADANALYSIS_TEST_PAUSE=<point>[,<point>...]`` makes a build print
``quadanalysis: test hook: paused at <point>`` on stderr and sleep
``QUADANALYSIS_TEST_PAUSE_SECONDS`` (default 30) at each named point: ``staged`` (half of the
files written into the staging directory), ``before-swap`` and ``after-swap``. Tests use it to
send a signal at a known moment of publishing; it has no other use.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import json
import os
import shutil
import stat
import sys
import tempfile
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path, PurePosixPath

from quadanalysis.interrupts import critical_section, raise_if_interrupted

__all__ = [
    "MANIFEST",
    "MAX_FOREIGN_ENTRIES",
    "OutputDirectory",
    "Staging",
    "check_output_file",
    "write_output_file",
    "test_pause",
]

#: The list of files a build wrote, kept in the output directory.
MANIFEST = ".quadanalysis-files.json"

#: More entries than this that no build wrote: the target is not a report directory.
MAX_FOREIGN_ENTRIES = 1000

#: What a directory without a manifest is read as holding of ours (older builds).
_LEGACY_NAMES = ("report.html", "report.pdf", "results.json")
_LEGACY_FIGURE_SUFFIXES = (".svg", ".png")

_PAUSE_VARIABLE = "QUADANALYSIS_TEST_PAUSE"


def test_pause(point: str) -> None:
    """The test hook (module docstring): pause at ``point`` if the environment names it."""
    wanted = os.environ.get(_PAUSE_VARIABLE)
    if not wanted or point not in {p.strip() for p in wanted.split(",")}:
        return
    try:
        seconds = float(os.environ.get(f"{_PAUSE_VARIABLE}_SECONDS", "30"))
    except ValueError:
        seconds = 30.0
    print(f"quadanalysis: test hook: paused at {point}", file=sys.stderr, flush=True)
    time.sleep(seconds)


test_pause.__test__ = False  # type: ignore[attr-defined]  # not a test for pytest


def _umask_mode(base: int) -> int:
    mask = os.umask(0)
    os.umask(mask)
    return base & ~mask


# --------------------------------------------------------------------------------------------
# the swap
# --------------------------------------------------------------------------------------------

_RENAME_EXCHANGE = 2
_AT_FDCWD = -100
_renameat2 = None
if sys.platform.startswith("linux"):
    try:
        _libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        _renameat2 = getattr(_libc, "renameat2", None)
        if _renameat2 is not None:
            _renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                                   ctypes.c_uint]  # fmt: skip
            _renameat2.restype = ctypes.c_int
    except OSError:  # pragma: no cover - no C library to load
        _renameat2 = None


def _exchange(a: Path, b: Path) -> bool:
    """Swap the directory entries ``a`` and ``b`` atomically; False if not supported here."""
    if _renameat2 is None:
        return False
    result = _renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE)
    if result == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False
    raise OSError(code, os.strerror(code), str(b))


_FS_IOC_GETFLAGS = 0x80086601  # Linux, <linux/fs.h>
_FS_IMMUTABLE_FL, _FS_APPEND_FL = 0x10, 0x20


def _immutable(path: Path) -> bool:
    """Whether ``path`` carries the immutable or append-only flag (which even root's rename
    obeys); False where the flags cannot be read."""
    if not sys.platform.startswith("linux"):
        return False
    import array
    import fcntl

    try:
        descriptor = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    except OSError:
        return False
    try:
        flags = array.array("l", [0])
        fcntl.ioctl(descriptor, _FS_IOC_GETFLAGS, flags, True)
    except OSError:
        return False
    finally:
        os.close(descriptor)
    return bool(flags[0] & (_FS_IMMUTABLE_FL | _FS_APPEND_FL))


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # somebody else's process
        return True
    return True


# --------------------------------------------------------------------------------------------
# the report directory
# --------------------------------------------------------------------------------------------


def _relative_files(root: Path) -> dict[str, os.DirEntry]:
    """Every entry under ``root`` (files, links, directories), by relative POSIX path."""
    found: dict[str, os.DirEntry] = {}
    pending = [("", root)]
    while pending:
        prefix, directory = pending.pop()
        with os.scandir(directory) as entries:
            for entry in entries:
                name = f"{prefix}{entry.name}"
                found[name] = entry
                if entry.is_dir(follow_symlinks=False):
                    pending.append((f"{name}/", Path(entry.path)))
    return found


def _our_names(root: Path, entries: Mapping[str, os.DirEntry]) -> set[str]:
    """The entries of ``root`` that a build of ours wrote (manifest, else the legacy names)."""
    try:
        listed = json.loads((root / MANIFEST).read_text(encoding="utf-8"))["files"]
        ours = {str(name) for name in listed}
    except (OSError, ValueError, KeyError, TypeError):
        ours = {name for name in _LEGACY_NAMES if name in entries}
        ours |= {
            name
            for name in entries
            if name.startswith("figures/")
            and name.count("/") == 1
            and name.endswith(_LEGACY_FIGURE_SUFFIXES)
        }
    return ours | {MANIFEST}


def _foreign(root: Path) -> dict[str, os.DirEntry]:
    """Entries of ``root`` that no build of ours wrote (directories only if they hold some)."""
    entries = _relative_files(root)
    ours = _our_names(root, entries)
    foreign: dict[str, os.DirEntry] = {}
    for name, entry in entries.items():
        if name in ours:
            continue
        if entry.is_dir(follow_symlinks=False):
            # kept if it holds something foreign, or is empty (somebody made it)
            inside = [n for n in entries if n.startswith(f"{name}/")]
            if inside and all(n in ours for n in inside):
                continue
        foreign[name] = entry
    return foreign


class OutputDirectory:
    """A report's output directory, checked before any work (module docstring).

    Parameters
    ----------
    out_dir : path-like
        The directory (created with its parents if missing).

    Raises
    ------
    ValueError
        One line naming ``out_dir``, its value and what is wrong: an empty path, an existing
        file, the current directory or a parent of it, a parent that cannot be created, a
        directory that cannot be read or is not a report directory.
    """

    def __init__(self, out_dir: str | os.PathLike) -> None:
        if isinstance(out_dir, str) and not out_dir.strip():
            raise ValueError("out_dir='' is invalid: give a directory path")
        self.given = str(out_dir)
        path = Path(out_dir).absolute()
        if path.is_symlink() and path.is_dir():
            path = Path(os.path.realpath(path))  # the link stays; its directory is published
        self.path = path
        if path.is_symlink() and not path.exists():
            raise self._invalid("it is a broken symbolic link")
        if path.exists() and not path.is_dir():
            raise self._invalid("it exists and is not a directory")
        cwd = Path.cwd().resolve()
        resolved = path.resolve()
        if resolved == cwd or resolved in cwd.parents:
            raise self._invalid(
                "it is the current directory or contains it (the report directory is replaced "
                "as a whole); give a directory of its own, such as reports/"
            )
        parent = path.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise self._invalid(
                f"its parent {str(parent)!r} cannot be created ({error.strerror or error})"
            ) from None
        if path.is_dir():
            try:
                foreign = _foreign(path)
            except OSError as error:
                raise self._invalid(f"it cannot be read ({error.strerror or error})") from None
            if len(foreign) > MAX_FOREIGN_ENTRIES:
                raise self._invalid(
                    f"it holds {len(foreign)} entries that no report build wrote (at most "
                    f"{MAX_FOREIGN_ENTRIES}: they are carried into every new build); give an "
                    "empty or a report directory"
                )
            figures = path / "figures"
            if figures.exists() and not figures.is_dir() or figures.is_symlink():
                raise self._invalid("its 'figures' is not a directory (the report writes one)")
            if os.path.ismount(path):
                raise self._invalid("it is a mount point, which cannot be replaced as a whole")
            if _immutable(path):
                raise self._invalid("it is immutable or append-only (chattr), so it cannot be "
                                    "replaced")  # fmt: skip
            self._check_sticky(path)

    def _invalid(self, why: str) -> ValueError:
        return ValueError(f"out_dir={self.given!r} is invalid: {why}")

    def _check_sticky(self, path: Path) -> None:
        # In a sticky directory (/tmp) only the owner of an entry may rename it.
        parent = path.parent.stat()
        if not parent.st_mode & stat.S_ISVTX or os.geteuid() == 0:
            return
        if os.geteuid() not in (parent.st_uid, path.stat().st_uid):
            raise self._invalid(
                f"{str(path.parent)!r} is sticky and the directory belongs to another user, so "
                "it cannot be replaced"
            )

    @contextmanager
    def staging(self) -> Iterator[Staging]:
        """Create the staging directory now (the write probe); remove it on leaving.

        Raises
        ------
        ValueError
            The parent directory is not writable (the probe failed).
        """
        stage = Staging(self)
        try:
            yield stage
        finally:
            stage.discard()


class Staging:
    """The staging directory of one build (:meth:`OutputDirectory.staging`)."""

    def __init__(self, target: OutputDirectory) -> None:
        self.target = target
        out = target.path
        self._remove_abandoned(out)
        try:
            self.path = Path(
                tempfile.mkdtemp(prefix=f".{out.name}.build-{os.getpid()}-", dir=out.parent)
            )
        except OSError as error:
            raise target._invalid(
                f"{str(out.parent)!r} is not writable ({error.strerror or error})"
            ) from None
        #: What :meth:`discard` removes: the staging directory, then the previous report.
        self._leftover: Path | None = self.path
        self._keep_leftover = False
        self.published: list[Path] = []

    @staticmethod
    def _remove_abandoned(out: Path) -> None:
        """Remove staging left by killed builds; put back a report a cut swap moved aside."""
        try:
            entries = list(os.scandir(out.parent))
        except OSError:
            return
        for entry in entries:
            for kind in ("build", "old"):
                prefix = f".{out.name}.{kind}-"
                if not entry.name.startswith(prefix):
                    continue
                pid_text = entry.name[len(prefix) :].split("-", 1)[0]
                if not pid_text.isdigit() or _pid_alive(int(pid_text)):
                    continue
                if kind == "old" and not out.exists():
                    try:
                        os.rename(entry.path, out)
                        continue
                    except OSError:
                        pass
                shutil.rmtree(entry.path, ignore_errors=True)

    def publish(self, files: Mapping[str, bytes]) -> list[Path]:
        """Write ``files`` (relative POSIX path → bytes) and put them in place as one.

        Returns
        -------
        list of Path
            The published files, in the output directory, in the order given.
        """
        out = self.target.path
        names = list(files)
        for name in names:
            parts = PurePosixPath(name).parts
            if not parts or name.startswith("/") or ".." in parts or name == MANIFEST:
                raise ValueError(f"file name {name!r} is invalid: give a relative path")
        file_mode = _umask_mode(0o666)
        half = len(names) // 2
        for index, name in enumerate(names):
            if index == half:
                test_pause("staged")
            target = self.path / name
            target.parent.mkdir(parents=True, exist_ok=True)
            _write_file(target, files[name])
            os.chmod(target, file_mode)
        manifest = {"format": 1, "files": sorted(names)}
        (self.path / MANIFEST).write_text(json.dumps(manifest, indent=1) + "\n", encoding="utf-8")
        os.chmod(self.path / MANIFEST, file_mode)
        existing = out.is_dir()
        carried = self._carry(out, set(names)) if existing else set()
        for directory in {(self.path / n).parent for n in names} - {self.path}:
            os.chmod(directory, _umask_mode(0o777))
        os.chmod(self.path, stat.S_IMODE(out.stat().st_mode) if existing else _umask_mode(0o777))
        test_pause("before-swap")
        raise_if_interrupted()  # one lost in a finalizer must not replace the old report
        self._leftover = self._swap(out, existing)
        test_pause("after-swap")
        if self._leftover is not None:
            self._keep_leftover = not self._carry_stragglers(
                self._leftover, out, carried | set(names)
            )
        self.published = [out / name for name in names]
        return self.published

    def _carry(self, out: Path, ours: set[str]) -> set[str]:
        """Hard-link (or copy) the foreign entries of ``out`` into the staging directory."""
        carried: set[str] = set()
        for name, entry in sorted(_foreign(out).items()):
            if name in ours:
                continue  # the build writes that name: its file replaces the old one
            destination = self.path / name
            if entry.is_dir(follow_symlinks=False):
                destination.mkdir(parents=True, exist_ok=True)
                shutil.copystat(entry.path, destination, follow_symlinks=False)
            else:
                destination.parent.mkdir(parents=True, exist_ok=True)
                _link_or_copy(Path(entry.path), destination)
            carried.add(name)
        return carried

    @staticmethod
    def _carry_stragglers(old: Path, out: Path, known: set[str]) -> bool:
        """Move into ``out`` the foreign files that appeared in the old directory while the
        new one was staged; False if one could not be moved (the old directory is kept)."""
        moved_all = True
        for name, entry in sorted(_foreign(old).items()):
            if name in known or entry.is_dir(follow_symlinks=False):
                continue
            destination = out / name
            try:
                if destination.exists() or destination.is_symlink():
                    raise FileExistsError(name)
                destination.parent.mkdir(parents=True, exist_ok=True)
                os.rename(entry.path, destination)
            except OSError:
                moved_all = False
        return moved_all

    def _swap(self, out: Path, existing: bool) -> Path | None:
        """Put the staging directory at ``out``; return where the previous report now is."""
        if not existing:
            try:
                os.rename(self.path, out)
                return None
            except OSError as error:
                if error.errno not in (errno.EEXIST, errno.ENOTEMPTY):
                    raise
                # created by somebody else meanwhile: swap with it
        if _exchange(self.path, out):
            return self.path  # the staging path now holds the previous report
        aside = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-{os.getpid()}-", dir=out.parent))
        with critical_section():
            os.rmdir(aside)
            os.rename(out, aside)
            try:
                os.rename(self.path, out)
            except BaseException:
                os.rename(aside, out)
                raise
        return aside

    def discard(self) -> None:
        """Remove the staging directory, or after publishing the previous report (kept if a
        file that no build wrote could not be moved out of it)."""
        path = self._leftover
        if path is None or self._keep_leftover or path == self.target.path:
            return
        shutil.rmtree(path, ignore_errors=True)


def _link_or_copy(source: Path, destination: Path) -> None:
    if source.is_symlink():
        os.symlink(os.readlink(source), destination)
        return
    try:
        os.link(source, destination)
    except OSError:
        shutil.copy2(source, destination)


def _write_file(path: Path, data: bytes) -> None:
    """Write one staged file (a separate function so that tests can interrupt it)."""
    with open(path, "wb") as stream:
        stream.write(data)


# --------------------------------------------------------------------------------------------
# single files
# --------------------------------------------------------------------------------------------


def _resolve_file(flag: str, path: str | os.PathLike) -> Path:
    text = os.fspath(path)
    if not text.strip():
        raise ValueError(f"{flag}='' is invalid: give a file path")
    target = Path(text)
    if target.is_symlink():
        target = Path(os.path.realpath(target))  # written through; the link stays
    if target.is_dir():
        raise ValueError(f"{flag}={text!r} is invalid: it is a directory; give a file path")
    parent = target.parent
    if not parent.exists():
        raise ValueError(f"{flag}={text!r} is invalid: directory {str(parent)!r} does not exist")
    if not parent.is_dir():
        raise ValueError(f"{flag}={text!r} is invalid: {str(parent)!r} is not a directory")
    return target


def _is_special(target: Path) -> bool:
    try:
        mode = target.stat().st_mode
    except OSError:
        return False
    return not stat.S_ISREG(mode)


def check_output_file(flag: str, path: str | os.PathLike) -> Path:
    """Check an output file path before any work: probe its directory by creating a file.

    Parameters
    ----------
    flag : str
        The option or field named in messages (``--csv``).
    path : path-like

    Returns
    -------
    Path
        Where the file will be written (a symbolic link resolved).

    Raises
    ------
    ValueError
        One line naming ``flag``, the path and the reason.
    """
    target = _resolve_file(flag, path)
    if _is_special(target):
        if not os.access(target, os.W_OK):
            raise ValueError(f"{flag}={os.fspath(path)!r} is invalid: it is not writable")
        return target
    try:
        handle, probe = tempfile.mkstemp(
            dir=target.parent, prefix=f".{target.name}.", suffix=".probe"
        )
        os.close(handle)
        os.unlink(probe)
    except OSError as error:
        raise ValueError(
            f"{flag}={os.fspath(path)!r} is invalid: directory {str(target.parent)!r} is not "
            f"writable ({error.strerror or error})"
        ) from None
    return target


def write_output_file(flag: str, path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` with the conventions of the module docstring.

    Parameters
    ----------
    flag : str
        Named in messages.
    path : path-like
    data : bytes

    Returns
    -------
    Path
        The file written (a symbolic link resolved).
    """
    target = _resolve_file(flag, path)
    if _is_special(target):
        with open(target, "wb") as stream:
            stream.write(data)
        return target
    try:
        mode = stat.S_IMODE(target.stat().st_mode)
    except FileNotFoundError:
        mode = _umask_mode(0o666)
    handle, temporary = tempfile.mkstemp(
        dir=target.parent, prefix=f".{target.name}.", suffix=".tmp"
    )
    try:
        with os.fdopen(handle, "wb") as stream:
            stream.write(data)
            os.fchmod(stream.fileno(), mode)
        os.replace(temporary, target)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
    return target
