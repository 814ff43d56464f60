"""``python -m ectlab.eval.cells``: write one suite x cell episode file."""
from __future__ import annotations

from ...tasks.suites import SUITES
from .registry import CELLS, PROTOCOLS
from .storage import write_cell_file


def main(argv=None) -> None:
    """``python -m ectlab.eval.cells --out-dir DIR --suite S --cell C --n N --seed K``: write
    ``DIR/S/C.hdf5`` with N episodes of every task (or ``--tasks``)."""
    import argparse
    ap = argparse.ArgumentParser(description="write one suite x cell episode file")
    ap.add_argument("--out-dir", required=True)
    ap.add_argument("--suite", required=True, choices=SUITES)
    ap.add_argument("--cell", required=True, choices=CELLS)
    ap.add_argument("--n", type=int, required=True)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--tasks", nargs="*", default=None)
    ap.add_argument("--image-size", type=int, default=64)
    ap.add_argument("--control-hz", type=float, default=20.0)
    ap.add_argument("--physics-dt", type=float, default=0.002)
    ap.add_argument("--protocol", choices=PROTOCOLS, default="fixed")
    a = ap.parse_args(argv)
    p = write_cell_file(a.out_dir, a.suite, a.cell, a.n, a.seed, tasks=a.tasks, image_size=a.image_size,
                        control_hz=a.control_hz, physics_dt=a.physics_dt, protocol=a.protocol)
    print(p)
