"""Threads: the C backend's physics thread pool (mujoco.rollout of every env for one control step, in chunks, on the
calling thread and helper threads), and the torch thread count of small policy batches."""

import contextlib
import threading

import mujoco
import torch
from mujoco import rollout as mj_rollout


class ChunkQueue:
    """What the threads of one PhysicsThreads share (and all they hold, so that an unclosed PhysicsThreads can still
    be garbage-collected): a mujoco.rollout and an MjData per thread, the current job and the next chunk's row."""

    def __init__(self, model: mujoco.MjModel, num_envs: int, threads: int):
        self.num_envs = num_envs
        # about 4 chunks per thread (load balance for contacts); one thread: one call over all envs
        self.chunk = num_envs if threads == 1 else -(-num_envs // (4 * threads))
        self.rollouts = [mj_rollout.Rollout(nthread=0) for _ in range(threads)]  # 0: on the calling thread
        self.datas = [mujoco.MjData(model) for _ in range(threads)]  # scratch, one per thread
        self.models = [model] * num_envs
        self.lock, self.next_row, self.job, self.errors, self.closed = threading.Lock(), 0, None, [], False
        self.go = [threading.Event() for _ in range(threads - 1)]
        self.done = [threading.Event() for _ in range(threads - 1)]

    def run_chunks(self, k: int):
        """Thread k takes the next chunk of envs until none is left."""
        state, ctrl, nstep, state_out, sensor_out = self.job
        while True:
            with self.lock:
                start = self.next_row
                self.next_row += self.chunk
            if start >= self.num_envs:
                return
            rows = slice(start, min(start + self.chunk, self.num_envs))
            self.rollouts[k].rollout(
                self.models[rows],
                [self.datas[k]],
                state[rows],
                ctrl[rows],
                control_spec=mujoco.mjtState.mjSTATE_CTRL,
                skip_checks=True,
                nstep=nstep,
                state=state_out[rows],
                sensordata=sensor_out[rows],
            )

    def helper(self, k: int):
        """Helper thread k (threads 1..): one job per `go`, until closed."""
        go, done = self.go[k - 1], self.done[k - 1]
        while True:
            go.wait()
            go.clear()
            if self.closed:
                return
            try:
                self.run_chunks(k)
            except BaseException as error:  # re-raised on the calling thread
                self.errors.append(error)
            finally:
                done.set()

    def stop_helpers(self):
        self.closed = True
        for go in self.go:
            go.set()


class PhysicsThreads:
    """mujoco.rollout of every env for one control step, on the calling thread and `threads - 1` helper threads,
    each running chunks of envs in turn until none is left (each env's physics is independent: the same numbers
    as one call over all envs, tests/test_ppo_stabilize.py). Why not mujoco.rollout's own thread pool: its workers
    sleep between calls and each call wakes them, which costs more the longer the loop works between calls
    (docs/ppo_stabilize.md, Speed); here the caller starts at once and a helper that wakes late takes fewer chunks
    (each step still waits for every helper to report done)."""

    def __init__(self, model: mujoco.MjModel, num_envs: int, threads: int):
        self.threads = max(1, min(threads, num_envs))
        self._work = ChunkQueue(model, num_envs, self.threads)
        self.datas = self._work.datas
        self._helpers = [
            threading.Thread(target=self._work.helper, args=(k,), daemon=True, name=f"physics-{k}")
            for k in range(1, self.threads)
        ]
        for thread in self._helpers:
            thread.start()

    def step(self, state, ctrl, nstep: int, state_out, sensor_out):
        """Physics of `nstep` substeps from `state` (N, nstate) under `ctrl` (N, nstep, nu), into the outputs
        (N, nstep, ...); arrays C-contiguous, the outputs written in place."""
        work = self._work
        if work.closed:
            raise RuntimeError("PhysicsThreads.step after close()")
        if not (state_out.flags.c_contiguous and sensor_out.flags.c_contiguous):
            raise ValueError("PhysicsThreads.step: the outputs must be C-contiguous (they are written in place)")
        work.job, work.next_row, work.errors = (state, ctrl, nstep, state_out, sensor_out), 0, []
        for go in work.go:
            go.set()
        try:
            work.run_chunks(0)
        finally:  # every helper has finished its chunks before step returns or raises, even on Ctrl-C
            interrupted = None
            for done in work.done:
                while not done.is_set():
                    try:
                        done.wait()
                    except KeyboardInterrupt as error:
                        interrupted = error
                done.clear()
            if interrupted is not None:
                raise interrupted
        if work.errors:
            raise work.errors[0]

    def close(self):
        if self._work.closed:
            return
        self._work.stop_helpers()
        for thread in self._helpers:
            thread.join()
        for rollout in self._work.rollouts:
            rollout.close()

    def __del__(self):  # an env never closed: its helpers end with it
        if hasattr(self, "_work"):
            self._work.stop_helpers()


SMALL_BATCH_ROWS = 512  # policy batches of up to this many rows run on one torch thread (torch_threads_for)


@contextlib.contextmanager
def torch_threads_for(rows: int):
    """Per-step policy work on `rows` rows (rollout, evaluation): at a few hundred rows each op is microseconds of
    work, and handing it to a second OpenMP thread costs more than it saves; on busy cores a descheduled worker stalls
    the op for a scheduler tick.
    So up to SMALL_BATCH_ROWS rows the block runs on one torch thread. The numbers are the same on one thread or two
    (tests/test_identical_metrics.py); the update's minibatches keep --torch-threads."""
    threads = torch.get_num_threads()
    if rows <= SMALL_BATCH_ROWS:
        torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)
