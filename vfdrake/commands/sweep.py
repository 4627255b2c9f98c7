"""``vfdrake sweep``: the whole task over randomized trials, in parallel worker processes.

``vfdrake sweep --trials N [--workers K] [--seed S] [--out DIR] [--scenario FILE] [--quick]
[--calibrate] [--engine local|dask] [--scheduler ADDRESS]`` randomizes the board's tilt (up to 10
degrees) and offset, the pen's pose, the dots, the calibration error, the image and force noise
and the cameras' capture offsets (nominal ranges: :mod:`vfdrake.runs.sweep`), runs the whole task
of each trial (one simulation: grasp, then draw) in a worker process and writes to ``--out``
(default ``out/sweep``):

* ``trials.csv``: one row per trial (``seed``, ``success``, ``force_max_N`` on the TRUE contact
  force, ``error``, ``wall_seconds``, ``rerun``, the sampled parameters, every scalar metric);
* ``summary.json`` / ``summary.md``: success rate, p5/p50/p95/max of each metric, the 5 worst
  trials by ``force_max_N`` and by ``line_deviation_max_mm`` with their seeds and rerun
  commands, the failures with their errors, the randomization ranges;
* ``metrics.json``: flat (``success_rate``, ``trials``, ``workers``, ``wall_seconds``,
  ``force_max_N_max``, ``<metric>_p50/_p95/_max``, ...);
* ``trials/<seed>/``: each trial's ``metrics.json``, ``scenario.yaml`` and console ``log.txt``.

Trial i has seed S + i; ``vfdrake sweep --trials 1 --seed <seed>`` (same ``--scenario``,
``--quick``, ``--calibrate``) reruns one trial alone. Results are written after every trial, so
an interrupted sweep keeps what it measured. The exit code is 0 when every trial succeeded.

Engines: ``local`` (default) is a process pool on this machine (``--workers``, default the
number of CPUs); ``dask`` runs the trials on ``dask.distributed`` (``pip install 'vfdrake[dask]'``):
the cluster at ``--scheduler ADDRESS``, or a local cluster of ``--workers`` processes. Workers of
an external cluster should be started with ``OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1`` (each row's
``blas_threads`` column shows what the worker had). The run is :func:`vfdrake.runs.sweep.run_sweep_job`.
"""
from __future__ import annotations

import sys
from pathlib import Path

from ..errors import BadInputError


#: Example command lines shown under ``--help`` (vfdrake.cli adds them as the epilog).
EXAMPLES = [
    "vfdrake sweep --trials 4 --workers 2 --quick --out out/sweep_quick",
    "vfdrake sweep --trials 50 --workers 2 --out out/sweep",
]


def register(subparsers):
    p = subparsers.add_parser("sweep", help="the whole task over randomized trials, in parallel workers",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--trials", type=int, default=50, help="number of trials (default 50)")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: the number of CPUs)")
    p.add_argument("--seed", type=int, default=0, help="seed of the first trial; trial i has seed SEED + i (default 0)")
    p.add_argument("--out", type=Path, default=Path("out/sweep"), help="output folder (default out/sweep)")
    p.add_argument("--scenario", type=Path, default=None,
                   help="base scenario to randomize (default: the default scenario)")
    p.add_argument("--quick", action="store_true",
                   help="quick trials (tests): draw only, from the pen-held start, 2 dots, 40 s limit")
    p.add_argument("--calibrate", action="store_true",
                   help="run the simulated calibration per trial instead of the sampled calibration error")
    p.add_argument("--engine", choices=("local", "dask"), default="local",
                   help="local process pool (default) or dask.distributed")
    p.add_argument("--scheduler", default=None,
                   help="dask scheduler address, tcp://HOST:PORT or tls://HOST:PORT (default: a local cluster "
                        "of WORKERS on 127.0.0.1, its scratch folder in OUT/dask-scratch)")
    p.add_argument("--tls-ca-file", type=Path, default=None, help="TLS: the CA certificate of a tls:// scheduler")
    p.add_argument("--tls-cert", type=Path, default=None, help="TLS: this client's certificate")
    p.add_argument("--tls-key", type=Path, default=None, help="TLS: this client's private key")
    p.add_argument("--features", choices=("rendered", "projected"), default=None,
                   help="how the cameras measure: rendered images (the scenario's default) or the known "
                        "dots projected through the true camera models, without rendering (fast)")
    p.set_defaults(func=run)


def run(args):
    from ..runs.sweep import run_sweep_job

    if args.trials < 1:
        raise BadInputError(f"--trials must be at least 1, got {args.trials}")
    if args.workers is not None and args.workers < 1:
        raise BadInputError(f"--workers must be at least 1, got {args.workers}")
    if args.scheduler and args.engine != "dask":
        raise BadInputError("--scheduler needs --engine dask")
    tls = {name: str(path) for name, path in (("tls_ca_file", args.tls_ca_file), ("tls_client_cert", args.tls_cert),
                                              ("tls_client_key", args.tls_key)) if path is not None}
    for name, path in tls.items():
        if not Path(path).is_file():
            raise BadInputError(f"--{name.replace('_client', '').replace('_', '-')} {path}: no such file")
    command_line = "vfdrake " + " ".join(sys.argv[1:]) if sys.argv and "vfdrake" in sys.argv[0] else None
    return run_sweep_job(args.trials, out=args.out, first_seed=args.seed, workers=args.workers,
                         scenario_path=args.scenario, quick=args.quick, calibrate=args.calibrate,
                         engine=args.engine, scheduler=args.scheduler, command_line=command_line,
                         features=args.features, tls=tls or None)
