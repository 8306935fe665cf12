"""Second-core worker process for :meth:`radar_repr_ros.dsp.RadarDSP.iter_maps`.

Why a process, not threads: the per-frame work is many short numpy/torch calls, and a second
thread would serialise on the GIL between them; OpenMP/BLAS threads only help the big GEMMs,
which are tiny here.  A spawned process (not forked: torch's OpenMP pool is not fork-safe)
holds its own maps object, built by a picklable factory (``functools.partial(RadarDSP,
config, **settings)``): this module never imports the processor, so the two do not import
each other.

Transport: cubes go through a shared-memory block (one ``memcpy`` of 2 MiB per frame instead
of pickling through a pipe), the maps come back through a second block; the pipe carries only
``(names, n)`` and ``"done"``.  The process starts in the background (interpreter, numpy, torch,
the kernels); until it reports ready, the parent computes every batch itself.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable, Iterable, Iterator
from multiprocessing import shared_memory
from typing import Any, Protocol

import numpy as np

from radar_repr_ros.config.radar_config import RadarConfig
from radar_repr_ros.dsp.validation import validate_cube

__all__ = ["MapsWorker", "MapsComputer"]

_LOOKAHEAD = 2  # batches computed here while the worker holds one, before waiting for it


def _shapes(config: RadarConfig, n: int):
    c, v, s = config.cube_shape
    return (n, c, v, s), (n, s, c), (n, s, config.num_angle_bins)


class MapsComputer(Protocol):
    """What the worker needs of a DSP object: ``maps(cubes) -> (rd, ra)``."""

    def maps(self, cubes: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


def _worker_main(
    conn: Any, config: RadarConfig, factory: Callable[[], MapsComputer]
) -> None:  # child process
    dsp = factory()
    dsp.maps(np.zeros(config.cube_shape, np.complex64) + 1)  # warm up plans and buffers
    conn.send("ready")
    blocks: dict[str, shared_memory.SharedMemory] = {}
    try:
        while True:
            msg = conn.recv()
            if msg is None:
                break
            in_name, out_name, n = msg
            for name in (in_name, out_name):
                if name not in blocks:
                    # the parent owns and unlinks the block; a spawned child shares the
                    # parent's resource tracker, so its registration is the same entry
                    blocks[name] = shared_memory.SharedMemory(name=name)
            xs, rs, as_ = _shapes(config, n)
            x = np.ndarray(xs, np.complex64, buffer=blocks[in_name].buf)
            out = np.ndarray(
                (int(np.prod(rs)) + int(np.prod(as_)),), np.float32, buffer=blocks[out_name].buf
            )
            try:
                rd, ra = dsp.maps(x)
                out[: rd.size] = rd.ravel()
                out[rd.size : rd.size + ra.size] = ra.ravel()
                conn.send("done")
            except Exception as exc:  # reported in the parent, as the same exception type
                conn.send(("error", type(exc).__name__, str(exc)))
            del x, out
    except (EOFError, KeyboardInterrupt):
        pass
    finally:
        for b in blocks.values():
            b.close()


class _WorkerDied(RuntimeError):
    """The worker process ended; its batch is recomputed in the caller's process."""


class MapsWorker:
    """One spawned worker process plus its shared-memory blocks (grown on demand)."""

    def __init__(self, config: RadarConfig, factory: Callable[[], MapsComputer]) -> None:
        self.config = config
        ctx = mp.get_context("spawn")
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(
            target=_worker_main,
            args=(child, config, factory),
            name="radar-dsp-worker",
            daemon=True,
        )
        self.proc.start()
        child.close()
        self.ready = False
        self.capacity = 0
        self.blocks: list[shared_memory.SharedMemory] = []
        self.shm_in: shared_memory.SharedMemory | None = None
        self.shm_out: shared_memory.SharedMemory | None = None

    def _poll_ready(self, timeout: float = 0.0) -> bool:
        """True when the worker has started and is alive (a dead worker is never fed again:
        the caller then computes every batch itself)."""
        if not self.proc.is_alive():
            self.ready = False
            return False
        if not self.ready:
            try:
                if self.conn.poll(timeout):
                    self.ready = self.conn.recv() == "ready"
            except (EOFError, OSError):  # died while starting
                self.ready = False
        return self.ready

    def _ensure_capacity(self, n: int) -> None:
        if n <= self.capacity:
            return
        xs, rs, as_ = _shapes(self.config, n)
        self._release()
        shm_in = shared_memory.SharedMemory(create=True, size=int(np.prod(xs)) * 8)
        shm_out = shared_memory.SharedMemory(
            create=True, size=(int(np.prod(rs)) + int(np.prod(as_))) * 4
        )
        self.shm_in, self.shm_out = shm_in, shm_out
        self.blocks = [shm_in, shm_out]
        self.capacity = n

    def _submit(self, x: np.ndarray) -> None:
        n = x.shape[0]
        self._ensure_capacity(n)
        xs, _, _ = _shapes(self.config, n)
        assert self.shm_in is not None and self.shm_out is not None  # by _ensure_capacity
        np.copyto(np.ndarray(xs, np.complex64, buffer=self.shm_in.buf), x)
        self.conn.send((self.shm_in.name, self.shm_out.name, n))

    def _collect(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        try:
            msg = self.conn.recv()
        except (EOFError, OSError):
            self.ready = False  # the caller computes everything itself from now on
            raise _WorkerDied(
                f"the DSP worker process ended unexpectedly (exit code {self.proc.exitcode})"
            ) from None
        if msg != "done":
            kind, text = (msg[1], msg[2]) if isinstance(msg, tuple) else ("RuntimeError", str(msg))
            raise (ValueError if kind == "ValueError" else RuntimeError)(text)
        _, rs, as_ = _shapes(self.config, n)
        assert self.shm_out is not None  # a batch was submitted
        out = np.ndarray(
            (int(np.prod(rs)) + int(np.prod(as_)),), np.float32, buffer=self.shm_out.buf
        )
        rd = out[: int(np.prod(rs))].reshape(rs).copy()
        ra = out[int(np.prod(rs)) :].reshape(as_).copy()
        del out
        return rd, ra

    def interleave(
        self, dsp: MapsComputer, items: Iterable[Any], get: Callable[[Any], np.ndarray]
    ) -> Iterator[tuple[Any, tuple[np.ndarray, np.ndarray]]]:
        """``(item, dsp.maps(get(item)))`` for every item, in order; the worker takes an item
        whenever it is idle, this process computes the others."""
        done: dict[int, tuple] = {}
        held: dict[int, Any] = {}
        busy: tuple[int, int, bool] | None = None  # (index, n, batched) held by the worker
        nxt = 0  # next index to yield

        def drain(block: bool) -> None:
            nonlocal busy
            if busy is not None and (block or self.conn.poll() or not self.proc.is_alive()):
                idx, n, batched = busy
                busy = None
                try:
                    rd, ra = self._collect(n)
                except _WorkerDied:  # only speed is lost: redo that batch here
                    done[idx] = dsp.maps(get(held[idx]))
                    return
                done[idx] = (rd, ra) if batched else (rd[0], ra[0])

        try:
            for idx, item in enumerate(items):
                held[idx] = item
                if busy is None and self._poll_ready():
                    x, batched = validate_cube(get(item), self.config, check_values=False)
                    self._submit(x)
                    busy = (idx, x.shape[0], batched)
                else:
                    done[idx] = dsp.maps(get(item))
                drain(block=busy is not None and busy[0] < idx - _LOOKAHEAD)
                while nxt in done:
                    yield held.pop(nxt), done.pop(nxt)
                    nxt += 1
            drain(block=True)
            while nxt in done:
                yield held.pop(nxt), done.pop(nxt)
                nxt += 1
        except GeneratorExit:
            if busy is not None:  # leave the pipe clean for the next call
                self._collect(busy[1])
            raise
        except BaseException:
            if busy is not None:
                try:
                    self._collect(busy[1])
                except Exception:  # the worker's own error: the first one is reported
                    pass
            raise

    def _release(self) -> None:
        for b in self.blocks:
            try:
                b.close()
                b.unlink()
            except FileNotFoundError:  # pragma: no cover
                pass
        self.blocks = []
        self.capacity = 0

    def close(self) -> None:
        try:
            if self.proc.is_alive():
                self.conn.send(None)
                self.proc.join(timeout=5)
        except (BrokenPipeError, OSError):  # pragma: no cover
            pass
        if self.proc.is_alive():  # pragma: no cover - stuck child
            self.proc.terminate()
            self.proc.join(timeout=2)
        self.conn.close()
        self._release()
