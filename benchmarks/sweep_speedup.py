"""Wall time of one sweep: serial vs a local process pool vs a Dask LocalCluster.

The same grid (by default 24 closed loops on UDDS: no cooling and rule-based,
six start temperatures, two start SOCs) runs three ways in one invocation:

* serial, in this process (:class:`qpbtm.sweep.SerialExecutor`);
* ``--workers`` processes of a fresh ``ProcessPoolExecutor``, its start-up included;
* a Dask ``LocalCluster`` of ``--workers`` single-threaded processes (its
  start-up timed apart from the sweep).

The three alternate ``--repeat`` times and the best time of each is kept.
It prints the wall times, the speed-ups over serial, whether the three result
frames agree bit for bit (timing columns aside) and the load average, since
other work on the machine distorts the ratio.

    python benchmarks/sweep_speedup.py [--workers 2] [--controllers none,rule-based] [--repeat 3]
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import importlib
import logging
import os
import time

import pandas as pd

from qpbtm import runner

sweep_mod = importlib.import_module("qpbtm.sweep")


def _grid(cycle: str, controllers: list[str]) -> dict:
    return {
        "cycle": cycle,
        "controller": controllers,
        "t0": [31.0, 33.0, 35.0, 37.0, 39.0, 41.0],
        "soc0": [0.6, 0.8],
    }


def _physics(frame: pd.DataFrame) -> pd.DataFrame:
    return frame.drop(columns=["wall_s"]).reset_index(drop=True)


def _timed(job) -> tuple[float, pd.DataFrame]:
    tic = time.perf_counter()
    frame = job()
    return time.perf_counter() - tic, frame


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--cycle", default="udds")
    parser.add_argument("--controllers", default="none,rule-based", help="comma-separated controller names")
    parser.add_argument("--repeat", type=int, default=3, help="best of this many sweeps per executor")
    args = parser.parse_args()
    controllers = args.controllers.split(",")
    for name in controllers:
        runner.build_controller(runner.RunOptions(controller=name))  # fails early if not available
    grid = _grid(args.cycle, controllers)
    n_runs = len(sweep_mod.expand_grid(grid))
    print(f"grid: {n_runs} runs ({args.cycle}; {', '.join(controllers)}); {os.cpu_count()} cores; "
          f"{args.workers} workers; best of {args.repeat} interleaved")

    from dask.distributed import Client, LocalCluster

    tic = time.perf_counter()
    cluster = LocalCluster(
        n_workers=args.workers, threads_per_worker=1, processes=True, dashboard_address=None,
        silence_logs=logging.CRITICAL,
    )
    client = Client(cluster)
    client.wait_for_workers(args.workers)
    start_s = time.perf_counter() - tic

    def pooled():
        with cf.ProcessPoolExecutor(args.workers) as pool:
            return sweep_mod.sweep(grid, pool)

    # interleaved repeats, best of each: other load on the machine hits all three alike
    load_before = os.getloadavg()[0]
    serial_s = pool_s = dask_s = float("inf")
    try:
        for _ in range(args.repeat):
            seconds, serial = _timed(lambda: sweep_mod.sweep(grid, "serial"))
            serial_s = min(serial_s, seconds)
            seconds, pool = _timed(pooled)
            pool_s = min(pool_s, seconds)
            seconds, on_dask = _timed(lambda: sweep_mod.sweep(grid, client))
            dask_s = min(dask_s, seconds)
    finally:
        client.close()
        cluster.close()
    failed = int(serial["error"].notna().sum())
    mean_run_s = serial["wall_s"].mean()

    same_pool = _physics(pool).equals(_physics(serial))
    same_dask = _physics(on_dask).equals(_physics(serial))
    print(f"mean single run: {mean_run_s:.3f} s; failed runs: {failed}; "
          f"1-min load average {load_before:.2f} before, {os.getloadavg()[0]:.2f} after")
    print(f"{'executor':<34} {'wall_s':>8} {'speed-up':>9}  identical to serial")
    print(f"{'serial (in process)':<34} {serial_s:8.2f} {1.0:9.2f}  -")
    print(f"{f'process pool, {args.workers} workers':<34} {pool_s:8.2f} {serial_s / pool_s:9.2f}  {same_pool}")
    print(f"{f'dask LocalCluster, {args.workers} workers':<34} {dask_s:8.2f} {serial_s / dask_s:9.2f}  {same_dask}"
          f"   (+ {start_s:.2f} s cluster start)")


if __name__ == "__main__":
    main()
