"""Controller wrappers: measurement noise, output delay, a faster outer sample rate, and
several controllers side by side in one batch.

Each wrapper is itself an :class:`~quadanalysis.controllers.base.AltitudeController` that holds
an inner controller, so they compose (``NoisyMeasurement(DelayedOutput(PID(...)), ...)``) and
the engine sees one controller. Names, settings and signals are the inner controller's.

:class:`StackedControllers` puts different controllers (same sample time) on consecutive runs
of one batch, so that one engine loop serves them all: every law is elementwise across runs,
so each part computes exactly the numbers it would compute in a batch of its own.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np

from quadanalysis.controllers.base import AltitudeController, Scalar

__all__ = [
    "ControllerWrapper",
    "NoisyMeasurement",
    "DelayedOutput",
    "MultiRate",
    "StackedControllers",
    "NoiseStreams",
    "noise_seed",
]


def noise_seed(seed: int, run: int) -> np.random.SeedSequence:
    """Seed of run ``run``'s noise generator: ``SeedSequence(seed, spawn_key=(run, 1))``.

    Draw ``run`` of a campaign owns the streams ``SeedSequence(seed, spawn_key=(run, k))``
    (the children of ``SeedSequence(seed, spawn_key=(run,))``): k = 0 draws its parameters
    (:func:`quadanalysis.robustness.campaign.draw_seed`), k = 1 its measurement noise, so
    both depend on the draw's index only, never on the chunk or the process it runs in.
    """
    return np.random.SeedSequence(int(seed), spawn_key=(int(run), 1))


class ControllerWrapper(AltitudeController):
    """Delegates everything to ``inner``; subclasses change ``altitude_thrust``.

    Parameters
    ----------
    inner : AltitudeController
    sample_time : float, optional
        The wrapper's sample time, s (default the inner controller's).
    """

    def __init__(self, inner: AltitudeController, sample_time: float | None = None) -> None:
        self.inner = inner
        self.name = inner.name
        super().__init__(
            inner.params, inner.sample_time if sample_time is None else sample_time, inner.attitude
        )

    @property
    def solver_failures(self) -> Any:
        """The inner controller's solver failure count (MPC), else 0."""
        return getattr(self.inner, "solver_failures", 0)

    @property
    def measurement_faults(self) -> Any:
        """The inner controller's count of non-finite measurements (sensor faults)."""
        return getattr(self.inner, "measurement_faults", 0)

    def reset(self, batch_size: int | None = None) -> None:
        self.batch_size = batch_size
        if hasattr(self, "inner"):
            self.inner.reset(batch_size)

    def set_preview(self, reference: Any) -> None:
        """Forwarded to the inner controller when it has a preview."""
        if hasattr(self.inner, "set_preview"):
            self.inner.set_preview(reference)

    def altitude_thrust(self, t, z, z_dot, phi, theta, z_d, z_d_dot, z_d_ddot):
        return self.inner.altitude_thrust(t, z, z_dot, phi, theta, z_d, z_d_dot, z_d_ddot)

    def signals(self) -> dict[str, Scalar]:
        return self.inner.signals()

    def settings(self) -> dict[str, Any]:
        return self.inner.settings()


class NoiseStreams:
    """The per-run noise generators of one batch, each run id's stream drawn once.

    Run id r draws from ``default_rng(noise_seed(seed, r))``, ``standard_normal((2, block))``
    per block of samples, however many runs (a sweep's runs share id 0) or wrappers (the
    controllers of a stacked batch see the same noise) use it. Wrappers sharing an instance
    must advance in step (one sample per call, as in
    :class:`StackedControllers`); a :meth:`register` after the first :meth:`draw` starts over
    (a new run).

    Parameters
    ----------
    seed : int
    block : int
        Samples drawn at a time per stream.
    """

    def __init__(self, seed: int, block: int = 1024) -> None:
        self.seed = int(seed)
        self.block = int(block)
        self._clear()

    def _clear(self) -> None:
        self._columns: dict[int, int] = {}
        self._generators: list[np.random.Generator] = []
        self._index = -1
        self._noise: np.ndarray | None = None

    def register(self, run_ids: Sequence[int]) -> np.ndarray:
        """The column of each run id in :meth:`draw`'s blocks (new ids get a generator)."""
        if self._index >= 0:
            self._clear()
        columns = []
        for run in run_ids:
            column = self._columns.get(run)
            if column is None:
                column = self._columns[run] = len(self._generators)
                self._generators.append(np.random.default_rng(noise_seed(self.seed, run)))
            columns.append(column)
        return np.asarray(columns, dtype=np.intp)

    def draw(self, index: int) -> np.ndarray:
        """Block ``index`` (0, 1, … in order) of every stream, shape (2, block, streams)."""
        if index == self._index + 1:
            draws = [g.standard_normal((2, self.block)) for g in self._generators]
            self._noise = np.stack(draws, axis=-1)
            self._index = index
        elif index != self._index or self._noise is None:
            raise RuntimeError(
                f"noise block {index} requested after block {self._index}: wrappers sharing "
                "NoiseStreams must advance together"
            )
        return self._noise


class NoisyMeasurement(ControllerWrapper):
    """Adds white Gaussian noise to the measured z (m) and ż (m/s) before the inner law.

    Run i of a batch draws from its own generator ``default_rng(noise_seed(seed, run_ids[i]))``
    (in blocks of ``block`` samples), so a run's noise does not depend on the batch it is in: a
    single run with ``run_ids=[i]`` sees exactly the noise of run i of the batch.

    Parameters
    ----------
    inner : AltitudeController
    sigma_z : float or ndarray (N,)
        Standard deviation of the noise on z, m.
    sigma_z_dot : float or ndarray (N,)
        Standard deviation of the noise on ż, m/s.
    seed : int
    run_ids : sequence of int, optional
        Identity of each run (default 0..N−1; 0 for a single run).
    block : int
        Samples drawn at a time per run.
    streams : NoiseStreams, optional
        Generators shared with other wrappers of the same batch (same seed and block); by
        default the wrapper has its own. Either way a run id's stream is drawn once.
    """

    def __init__(
        self,
        inner: AltitudeController,
        sigma_z: Any,
        sigma_z_dot: Any,
        seed: int,
        run_ids: Sequence[int] | None = None,
        block: int = 1024,
        streams: NoiseStreams | None = None,
    ) -> None:
        self.sigma_z = sigma_z
        self.sigma_z_dot = sigma_z_dot
        self.seed = int(seed)
        self.run_ids = None if run_ids is None else [int(r) for r in run_ids]
        self.block = int(block)
        if streams is not None and (streams.seed != self.seed or streams.block != self.block):
            raise ValueError("shared NoiseStreams must have the wrapper's seed and block")
        self.streams = streams
        self._ready = False
        super().__init__(inner)
        self._ready = True

    def reset(self, batch_size: int | None = None) -> None:
        super().reset(batch_size)
        if not self._ready:  # the base constructor's reset(); the engine resets before a run
            return
        n = 1 if batch_size is None else batch_size
        ids = self.run_ids if self.run_ids is not None else list(range(n))
        if len(ids) != n:
            raise ValueError(f"NoisyMeasurement has {len(ids)} run ids for a batch of {n}")
        streams = self.streams if self.streams is not None else NoiseStreams(self.seed, self.block)
        self._streams = streams
        self._columns = streams.register(ids)
        # the block's columns are this wrapper's runs already (ids 0..N-1 of its own streams)
        self._own_columns = self.streams is None and bool(
            np.array_equal(self._columns, np.arange(n))
        )
        self._block_index = -1
        # one run: plain floats (the engine's float path), also from arrays of shape (1,)
        self._sigma = (
            (float(np.reshape(self.sigma_z, -1)[0]), float(np.reshape(self.sigma_z_dot, -1)[0]))
            if batch_size is None
            else (self.sigma_z, self.sigma_z_dot)
        )
        self._position = self.block
        self._noise: np.ndarray | None = None

    def _next(self) -> tuple[Any, Any]:
        if self._position >= self.block:
            # (2, block, N): z and ż noise for the next block of samples of every run
            self._block_index += 1
            noise = self._streams.draw(self._block_index)
            self._noise = noise if self._own_columns else noise[..., self._columns]
            if self.batch_size is None:
                self._noise_list = self._noise.tolist()
            else:
                # σ·n for the whole block at once: the same products as sample by sample
                sigma_z, sigma_z_dot = self._sigma
                self._scaled = (sigma_z * self._noise[0], sigma_z_dot * self._noise[1])
            self._position = 0
        k = self._position
        self._position += 1
        if self.batch_size is None:
            return self._noise_list[0][k][0], self._noise_list[1][k][0]
        return self._noise[0, k], self._noise[1, k]

    def altitude_thrust(self, t, z, z_dot, phi, theta, z_d, z_d_dot, z_d_ddot):
        if self.batch_size is not None:
            self._next()
            k = self._position - 1
            z = z + self._scaled[0][k]
            z_dot = z_dot + self._scaled[1][k]
            return self.inner.altitude_thrust(t, z, z_dot, phi, theta, z_d, z_d_dot, z_d_ddot)
        n_z, n_z_dot = self._next()
        sigma_z, sigma_z_dot = self._sigma
        z = z + sigma_z * n_z
        z_dot = z_dot + sigma_z_dot * n_z_dot
        return self.inner.altitude_thrust(t, z, z_dot, phi, theta, z_d, z_d_dot, z_d_ddot)


class DelayedOutput(ControllerWrapper):
    """Applies the inner controller's output ``delay`` samples late (a FIFO).

    The first ``delay`` samples apply the nominal hover thrust m g (N) of the inner controller's
    vehicle.
    """

    def __init__(self, inner: AltitudeController, delay: int) -> None:
        if not (isinstance(delay, int) and delay >= 0):
            raise ValueError(f"delay={delay!r} must be an integer >= 0 (samples)")
        self.delay = delay
        super().__init__(inner)

    def reset(self, batch_size: int | None = None) -> None:
        super().reset(batch_size)
        if not hasattr(self, "delay"):
            return
        hover = self.params.hover_thrust
        fill: Scalar = hover if batch_size is None else np.full(batch_size, hover)
        self._fifo: deque = deque([fill] * self.delay)

    def altitude_thrust(self, t, z, z_dot, phi, theta, z_d, z_d_dot, z_d_ddot):
        u1 = self.inner.altitude_thrust(t, z, z_dot, phi, theta, z_d, z_d_dot, z_d_ddot)
        if self.delay == 0:
            return u1
        self._fifo.append(u1)
        return self._fifo.popleft()


class MultiRate(ControllerWrapper):
    """Runs at ``sample_time`` (for example the plant step) but calls the inner law only every
    ``inner.sample_time`` and holds its output in between.

    The engine then samples the attitude stabilizer at the faster rate while the altitude law
    keeps its own sample time (and sees the same measurements at the same instants).
    """

    def __init__(self, inner: AltitudeController, sample_time: float) -> None:
        ratio = round(inner.sample_time / sample_time)
        if ratio < 1 or abs(ratio * sample_time - inner.sample_time) > 1e-9:
            raise ValueError(
                f"sample_time={sample_time!r} must divide the inner sample time "
                f"{inner.sample_time!r} a whole number of times"
            )
        self.ratio = ratio
        super().__init__(inner, sample_time)

    def reset(self, batch_size: int | None = None) -> None:
        super().reset(batch_size)
        self._count = 0
        self._held: Scalar = None

    def altitude_thrust(self, t, z, z_dot, phi, theta, z_d, z_d_dot, z_d_ddot):
        if self._count % self.ratio == 0:
            self._held = self.inner.altitude_thrust(t, z, z_dot, phi, theta, z_d, z_d_dot, z_d_ddot)
        self._count += 1
        return self._held


def _part(value: Any, index: slice) -> Any:
    """Rows ``index`` of a batch argument (floats, the engine's references, pass unchanged)."""
    return value[index] if isinstance(value, np.ndarray) and value.ndim else value


class StackedControllers(AltitudeController):
    """Several controllers in one batch: part i drives runs [offset_i, offset_i + n_i).

    Each part is called with its own rows of the measurements and returns its own thrusts; the
    outputs are concatenated in part order. The parts must share the sample time (the engine
    calls the stack at that rate) and the attitude stabilizer (the engine asks the stack for
    U2..U4 on the whole batch). Batch mode only.

    Parameters
    ----------
    parts : sequence of (AltitudeController, int)
        Each controller and its number of runs.
    """

    def __init__(self, parts: Sequence[tuple[AltitudeController, int]]) -> None:
        if not parts:
            raise ValueError("StackedControllers needs at least one part")
        first = parts[0][0]
        for law, size in parts:
            if not (isinstance(size, int) and size >= 1):
                raise ValueError(f"part {law.name} has {size!r} runs; must be an integer >= 1")
            if abs(law.sample_time - first.sample_time) > 1e-12:
                raise ValueError(
                    f"sample times differ: {law.name} {law.sample_time!r} s, "
                    f"{first.name} {first.sample_time!r} s"
                )
            if law.attitude is not first.attitude:
                raise ValueError("stacked controllers must share one attitude stabilizer")
        self.parts = [law for law, _ in parts]
        self.sizes = [size for _, size in parts]
        offsets = np.cumsum([0, *self.sizes]).tolist()
        self.slices = [slice(a, b) for a, b in zip(offsets[:-1], offsets[1:], strict=True)]
        self.name = "+".join(law.name for law in self.parts)
        self._ready = False
        super().__init__(first.params, first.sample_time, first.attitude)
        self._ready = True

    @property
    def total(self) -> int:
        """Runs of the whole batch."""
        return int(sum(self.sizes))

    def reset(self, batch_size: int | None = None) -> None:
        self.batch_size = batch_size
        if not getattr(self, "_ready", False):  # the base constructor's reset()
            return
        if batch_size != self.total:
            raise ValueError(
                f"StackedControllers has {self.total} runs; reset with batch_size={batch_size!r}"
            )
        for law, size in zip(self.parts, self.sizes, strict=True):
            law.reset(size)

    def set_preview(self, reference: Any) -> None:
        for law in self.parts:
            if hasattr(law, "set_preview"):
                law.set_preview(reference)

    def altitude_thrust(self, t, z, z_dot, phi, theta, z_d, z_d_dot, z_d_ddot):
        out = []
        rest = (phi, theta, z_d, z_d_dot, z_d_ddot)
        per_run = any(isinstance(v, np.ndarray) and v.ndim for v in rest)
        for law, rows, size in zip(self.parts, self.slices, self.sizes, strict=True):
            if per_run:
                u1 = law.altitude_thrust(t, z[rows], z_dot[rows], *(_part(v, rows) for v in rest))
            else:  # the engine's hover batches: level attitude and the reference as floats
                u1 = law.altitude_thrust(t, z[rows], z_dot[rows], *rest)
            if not (isinstance(u1, np.ndarray) and u1.shape == (size,)):
                u1 = np.broadcast_to(np.asarray(u1, dtype=float), (size,))
            out.append(u1)
        return np.concatenate(out)

    @property
    def solver_failures(self) -> np.ndarray:
        """Per run: the solver failure count of its part's controller (0 without a solver)."""
        return np.concatenate(
            [
                np.broadcast_to(np.asarray(getattr(law, "solver_failures", 0)), (size,))
                for law, size in zip(self.parts, self.sizes, strict=True)
            ]
        )

    @property
    def measurement_faults(self) -> np.ndarray:
        """Per run: the sensor-fault count of its part's controller."""
        return np.concatenate(
            [
                np.broadcast_to(np.asarray(getattr(law, "measurement_faults", 0)), (size,))
                for law, size in zip(self.parts, self.sizes, strict=True)
            ]
        )

    def signals(self) -> dict[str, Scalar]:
        """Every part's signals over the whole batch (NaN on the runs of parts without it)."""
        per_part = [law.signals() for law in self.parts]
        keys = sorted({key for signals in per_part for key in signals})
        out: dict[str, Scalar] = {}
        for key in keys:
            pieces = []
            for signals, size in zip(per_part, self.sizes, strict=True):
                value = signals.get(key, np.nan)
                pieces.append(np.broadcast_to(np.asarray(value, dtype=float), (size,)))
            out[key] = np.concatenate(pieces)
        return out

    def settings(self) -> dict[str, Any]:
        return {
            "parts": [
                {"name": law.name, "runs": size, "settings": law.settings()}
                for law, size in zip(self.parts, self.sizes, strict=True)
            ]
        }
