"""Slots of episode runners (:class:`RunnerPool`), in this process or spread over
``workers`` spawned subprocesses, each executing its envs' chunks."""
from __future__ import annotations

from dataclasses import asdict

from .config import RolloutConfig
from .runner import EpisodeRunner


def _worker_main(conn, cfg_dict: dict, n_slots: int) -> None:  # pragma: no cover - runs in a subprocess
    cfg = RolloutConfig(**cfg_dict)
    runners = [EpisodeRunner(cfg) for _ in range(n_slots)]
    try:
        while True:
            msg = conn.recv()
            if msg is None:
                break
            out = []
            for op, slot, *args in msg:
                r = runners[slot]
                if op == "start":
                    out.append(r.start(*args))
                elif op == "run":
                    obs = r.run(*args)
                    out.append((obs, r.finish() if obs is None else None))
            conn.send(out)
    finally:
        for r in runners:
            r.close()


class RunnerPool:
    """Slots 0..n-1, each an EpisodeRunner here or in one of ``workers`` subprocesses."""

    def __init__(self, cfg: RolloutConfig, n: int):
        self.cfg, self.n = cfg, n
        self.procs, self.conns = [], []
        if cfg.workers <= 0:
            self.local = [EpisodeRunner(cfg) for _ in range(n)]
            return
        import multiprocessing as mp
        ctx = mp.get_context("spawn")
        w = min(cfg.workers, n)
        self.owner = [s % w for s in range(n)]
        self.index = [s // w for s in range(n)]
        for k in range(w):
            a, b = ctx.Pipe()
            slots = sum(1 for s in range(n) if s % w == k)
            p = ctx.Process(target=_worker_main, args=(b, asdict(cfg), slots), daemon=True)
            p.start()
            self.procs.append(p)
            self.conns.append(a)

    def call(self, ops: list[tuple]) -> list:
        """ops: (op, slot, *args) -> results in the same order."""
        if not self.procs:
            out = []
            for op, slot, *args in ops:
                r = self.local[slot]
                if op == "start":
                    out.append(r.start(*args))
                else:
                    obs = r.run(*args)
                    out.append((obs, r.finish() if obs is None else None))
            return out
        per = [[] for _ in self.conns]
        where = []
        for i, (op, slot, *args) in enumerate(ops):
            k = self.owner[slot]
            where.append((k, len(per[k])))
            per[k].append((op, self.index[slot], *args))
        for k, msgs in enumerate(per):
            if msgs:
                self.conns[k].send(msgs)
        res = [self.conns[k].recv() if msgs else [] for k, msgs in enumerate(per)]
        return [res[k][j] for k, j in where]

    def close(self) -> None:
        if not self.procs:
            for r in self.local:
                r.close()
            return
        for c in self.conns:
            try:
                c.send(None)
            except (BrokenPipeError, OSError):
                pass
        for p in self.procs:
            p.join(timeout=10)
            if p.is_alive():
                p.terminate()
