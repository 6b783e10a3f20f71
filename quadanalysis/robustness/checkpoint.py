"""Where a campaign's finished chunks are kept: in memory, or in a checkpoint directory.

A checkpoint directory holds::

    manifest.json          the campaign: settings hash, draws, chunk size, controllers, seed
    chunks/chunk-NNNNNNN.npz   one finished chunk's per-draw columns
    parts/<part>.json      one finished fixed part (sweeps, stability bounds, coupled study)
    campaign.json          the finished campaign's result (what ``--json`` prints, less timings)

Every file is written to a temporary name in its own directory and moved into place with
``os.replace``, so a campaign killed at any moment (SIGKILL included) leaves only whole files;
temporaries left by a kill are removed when the directory is opened again. Resuming with the
same command computes only what is missing and gives the identical result. A directory written
by another campaign (other settings hash, draws or controllers) is refused with
:class:`CheckpointError`, a ``ValueError`` the command line turns into exit status 2.

:class:`MemoryStore` keeps the same things in memory (no checkpoint). Both give the per-draw
columns one at a time, in draw order, over the finished chunks.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from quadanalysis.atomic_files import write_atomically
from quadanalysis.robustness.chunks import CampaignPlan, ChunkResult

__all__ = [
    "CAMPAIGN_FILE",
    "CheckpointError",
    "CheckpointStore",
    "MemoryStore",
    "load_campaign",
    "open_store",
    "report_campaign",
]

#: Name of the finished campaign's result in a checkpoint directory.
CAMPAIGN_FILE = "campaign.json"
_MANIFEST = "manifest.json"
_FORMAT = 1
_KIND = "quadanalysis robustness campaign"


class CheckpointError(ValueError):
    """A checkpoint directory that cannot be used for this campaign (exit status 2)."""


class MemoryStore:
    """Finished chunks and parts of one campaign, in memory."""

    def __init__(self, plan: CampaignPlan) -> None:
        self.plan = plan
        self._chunks: dict[int, ChunkResult] = {}
        self._parts: dict[str, Any] = {}
        #: Draws finished before this process started (a resumed checkpoint).
        self.resumed_draws = 0
        self.chunk_size = plan.chunk_size

    @property
    def directory(self) -> Path | None:
        return None

    def done_chunks(self) -> set[int]:
        return set(self._chunks)

    def put_chunk(self, result: ChunkResult) -> None:
        self._chunks[result.index] = _compact(result)

    def parts(self) -> dict[str, Any]:
        return dict(self._parts)

    def put_part(self, name: str, data: Any) -> None:
        self._parts[name] = data

    def completed_draws(self) -> int:
        return sum(c.stop - c.start for c in self._chunks.values())

    def column(self, key: str) -> np.ndarray:
        """Column ``key`` over the finished chunks, in draw order."""
        order = sorted(self._chunks)
        if not order:
            return np.empty(0)
        return np.concatenate([self._chunks[i].columns[key] for i in order])

    def finish(self, campaign: dict[str, Any]) -> None:
        """Nothing to keep in memory beyond the run."""

    def close(self) -> None:
        self._chunks.clear()


def _compact(result: ChunkResult) -> ChunkResult:
    """The result without its timing fields' process-specific objects (columns only)."""
    return ChunkResult(result.index, result.start, result.stop, dict(result.columns))


def _write_json(path: Path, data: Any) -> None:
    # key order kept: a resumed part must read back exactly as it was computed (the verdict
    # lists its comparisons in the order of the sweeps)
    text = json.dumps(data, indent=1, allow_nan=False)
    write_atomically(path, lambda stream: stream.write(text.encode("utf-8")), sync=True)


def _manifest(plan: CampaignPlan) -> dict[str, Any]:
    return {
        "format": _FORMAT,
        "kind": _KIND,
        "settings_hash": plan.hash,
        "samples": plan.samples,
        "chunk_size": plan.chunk_size,
        "controllers": list(plan.controllers),
        "seed": plan.robustness.seed,
    }


class CheckpointStore(MemoryStore):
    """Finished chunks and parts of one campaign in a directory (module docstring).

    Parameters
    ----------
    plan : CampaignPlan
    directory : str or Path
        Created if missing. An existing checkpoint of the same campaign is resumed (its chunk
        size is kept, whatever ``plan.chunk_size`` says); one of another campaign is refused.
    flag : str
        How the directory was given, for messages (``--checkpoint`` or the config key).
    temporary : bool
        Delete the directory on :meth:`close` (a spill area for campaigns too large to keep in
        memory).

    Raises
    ------
    CheckpointError
        The path is not a directory, is a directory of something else, or holds another
        campaign.
    """

    def __init__(
        self,
        plan: CampaignPlan,
        directory: str | Path,
        *,
        flag: str = "--checkpoint",
        temporary: bool = False,
    ) -> None:
        super().__init__(plan)
        self.temporary = temporary
        self.flag = flag
        self._directory = Path(directory)
        self._open()

    @property
    def directory(self) -> Path:
        return self._directory

    def _refuse(self, why: str) -> CheckpointError:
        return CheckpointError(f"{self.flag}={str(self._directory)!r} is invalid: {why}")

    def _open(self) -> None:
        root = self._directory
        if root.exists() and not root.is_dir():
            raise self._refuse("it is not a directory")
        try:
            root.mkdir(parents=True, exist_ok=True)
            (root / "chunks").mkdir(exist_ok=True)
            (root / "parts").mkdir(exist_ok=True)
        except OSError as error:
            raise self._refuse(f"cannot create it ({error.strerror})") from None
        manifest_path = root / _MANIFEST
        wanted = _manifest(self.plan)
        if manifest_path.exists():
            try:
                found = json.loads(manifest_path.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                raise self._refuse(f"its {_MANIFEST} is unreadable") from None
            if not isinstance(found, dict) or found.get("kind") != _KIND:
                raise self._refuse("it is not a campaign checkpoint")
            for key, label in (
                ("settings_hash", "settings hash"),
                ("samples", "draws"),
                ("controllers", "controllers"),
            ):
                if found.get(key) != wanted[key]:
                    raise self._refuse(
                        f"it holds another campaign ({label} {found.get(key)!r}; this one has "
                        f"{wanted[key]!r}): give another directory or delete it"
                    )
            size = found.get("chunk_size")
            if not (isinstance(size, int) and size >= 1):
                raise self._refuse(f"its {_MANIFEST} has chunk_size={size!r}")
            self.chunk_size = size
        else:
            others = [p for p in root.iterdir() if p.name not in ("chunks", "parts")]
            if others or any((root / "chunks").iterdir()) or any((root / "parts").iterdir()):
                raise self._refuse(f"it is not empty and has no {_MANIFEST}")
            _write_json(manifest_path, wanted)
        for stale in [*root.glob(".*.tmp"), *root.glob("*/.*.tmp")]:
            stale.unlink(missing_ok=True)  # left by a kill between write and rename
        self._done = {}
        for path in sorted((root / "chunks").glob("chunk-*.npz")):
            try:
                index = int(path.stem.split("-")[1])
            except (IndexError, ValueError):
                continue
            self._done[index] = path
        self._parts = {}
        for path in sorted((root / "parts").glob("*.json")):
            self._parts[path.stem] = json.loads(path.read_text(encoding="utf-8"))
        self.resumed_draws = self.completed_draws()

    def _chunk_path(self, index: int) -> Path:
        return self._directory / "chunks" / f"chunk-{index:07d}.npz"

    def done_chunks(self) -> set[int]:
        return set(self._done)

    def put_chunk(self, result: ChunkResult) -> None:
        path = self._chunk_path(result.index)
        arrays = {"_range": np.array([result.start, result.stop], dtype=np.int64)}
        arrays.update(result.columns)
        write_atomically(path, lambda stream: np.savez(stream, **arrays), sync=True)
        self._done[result.index] = path

    def put_part(self, name: str, data: Any) -> None:
        _write_json(self._directory / "parts" / f"{name}.json", data)
        self._parts[name] = data

    def _ranges(self) -> dict[int, tuple[int, int]]:
        size, total = self.chunk_size, self.plan.samples
        return {i: (i * size, min((i + 1) * size, total)) for i in self._done}

    def completed_draws(self) -> int:
        return sum(stop - start for start, stop in self._ranges().values())

    def column(self, key: str) -> np.ndarray:
        order = sorted(self._done)
        if not order:
            return np.empty(0)
        parts = []
        ranges = self._ranges()
        for index in order:
            with np.load(self._done[index]) as data:
                start, stop = (int(v) for v in data["_range"])
                column = data[key]
            if (start, stop) != ranges[index] or column.shape != (stop - start,):
                raise self._refuse(f"chunk file {self._done[index].name} does not match")
            parts.append(column)
        return np.concatenate(parts)

    def finish(self, campaign: dict[str, Any]) -> None:
        """Keep the finished campaign's result (``campaign.json``) for the report to read."""
        if not self.temporary:
            _write_json(self._directory / CAMPAIGN_FILE, campaign)

    def close(self) -> None:
        if self.temporary:
            shutil.rmtree(self._directory, ignore_errors=True)


#: Draws above which a campaign without a checkpoint keeps its chunks in a temporary directory
#: instead of memory (95 bytes a draw and controller pair in memory otherwise).
SPILL_DRAWS = 1_000_000


def open_store(plan: CampaignPlan, checkpoint: str | Path | None, flag: str = "--checkpoint"):
    """The store of ``plan``: the checkpoint directory if given; else memory, or a temporary
    directory for campaigns of more than :data:`SPILL_DRAWS` draws."""
    if checkpoint is not None:
        return CheckpointStore(plan, checkpoint, flag=flag)
    if plan.samples > SPILL_DRAWS:
        spill = tempfile.mkdtemp(prefix="quadanalysis-campaign-")
        return CheckpointStore(plan, spill, flag="spill directory", temporary=True)
    return MemoryStore(plan)


def load_campaign(directory: str | Path, what: str = "campaign") -> dict[str, Any]:
    """The finished campaign kept in checkpoint ``directory`` (its ``campaign.json``).

    Raises
    ------
    CheckpointError
        No finished campaign there (``what`` names the setting in the message).
    """
    path = Path(directory) / CAMPAIGN_FILE
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise CheckpointError(
            f"{what}={str(directory)!r} is invalid: no finished campaign there ({CAMPAIGN_FILE} "
            "is written when every chunk is done)"
        ) from None
    except (OSError, ValueError) as error:
        raise CheckpointError(
            f"{what}={str(directory)!r}: {CAMPAIGN_FILE} unreadable ({error})"
        ) from None
    if not isinstance(data, dict) or "summary" not in data:
        raise CheckpointError(f"{what}={str(directory)!r}: {CAMPAIGN_FILE} is not a campaign")
    return data


def report_campaign(settings: Any) -> dict[str, Any]:
    """The finished campaign ``[report] campaign`` names, checked against ``settings``.

    Raises
    ------
    CheckpointError
        No finished campaign there, or one computed with other settings (its settings hash,
        recorded in the manifest, differs from this config's).
    """
    from quadanalysis.robustness.chunks import campaign_hash

    directory = Path(settings.report.campaign)
    what = "config key [report] campaign"
    data = load_campaign(directory, what)
    try:
        manifest = json.loads((directory / _MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        raise CheckpointError(f"{what}={str(directory)!r}: its {_MANIFEST} is unreadable") from None
    controllers = tuple(manifest.get("controllers", ()))
    expected = campaign_hash(settings, controllers)
    if manifest.get("settings_hash") != expected:
        raise CheckpointError(
            f"{what}={str(directory)!r} was computed with other settings (settings hash "
            f"{manifest.get('settings_hash')!r}; this config gives {expected!r})"
        )
    return data
