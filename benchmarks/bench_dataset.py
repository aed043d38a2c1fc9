"""Dataset generation benchmark (issue 4).

    python benchmarks/bench_dataset.py [--designs 4] [--nx 41 --ny 31]

Generates the same small design space with 1 and with 2 worker processes and prints
equilibria per second, the parallel efficiency, each worker's peak memory after every
design (flat over the run means no leak), and the Parquet file size per record.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from physics.dataset import DesignSpace, generate, read_dataset


def run(space, workers):
    with tempfile.TemporaryDirectory() as tmp:
        peaks, n = [], [0]

        def seen(rec):
            peaks.append(rec["worker_peak_mb"])
            n[0] += len(rec["points"])

        t = time.perf_counter()
        generate(space, Path(tmp), workers=workers, progress=False, on_design=seen)
        wall = time.perf_counter() - t
        size = (Path(tmp) / "points.parquet").stat().st_size + (Path(tmp) / "boundaries.parquet").stat().st_size
        rows = len(read_dataset(Path(tmp))[0]["tp_nm"])
    return wall, n[0], peaks, size / rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--designs", type=int, default=4)
    ap.add_argument("--nx", type=int, default=41)
    ap.add_argument("--ny", type=int, default=31)
    args = ap.parse_args()
    space = DesignSpace(name="bench", parameters={"tp_nm": [0.0, 30.0], "lube_nm": [0.8, 1.2],
                                                  "steepness": [0.8, 1.25]},
                        samples=args.designs, grid={"nx": args.nx, "ny": args.ny})
    base = None
    for workers in (1, 2):
        wall, n, peaks, per_row = run(space, workers)
        rate = n / wall
        base = base or rate
        print(f"{workers} worker(s): {n} equilibria in {wall:.1f} s = {rate:.2f} equilibria/s, "
              f"parallel efficiency {rate / base / workers:.2f}")
        print(f"   worker peak memory after each design (MB): {', '.join(f'{p:.0f}' for p in peaks)}")
        print(f"   file size {per_row:.0f} bytes per record (points + boundaries, zstd Parquet)")


if __name__ == "__main__":
    main()
