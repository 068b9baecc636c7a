"""pfh-fit on 60 s at 1 kHz of the realistic preset with position noise: precision and speed.

The recording: the identification drive of ``config/identify.yaml`` through the realistic
preset (``config/actuator_realistic.yaml``), position noise of 2 nm, 10 nm and 1 um on the
PSA, APA and PHA (about 0.01 % of each stroke). The fit starts from a base file whose fitted
values are off by 5-50 % (the preset's structure otherwise) and fits Bouc-Wen, creep and the
seal friction. Printed:

- each fitted parameter beside the preset's value, and whether it is within 2 %;
- the RMS error on a held-out drive (the paper's 0-150 V at 1 Hz from 0 V, then 40 Vpp at
  15 Hz) for the
  hysteresis model, and beside it the linear model's (the same fit without hysteresis);
- the fit's time, wall clock and CPU, beside the baseline: a plain
  ``scipy.optimize.least_squares`` over a pure-Python simulation of the same model (the same
  kernel with numba's compilation disabled, in a subprocess). A pure-Python simulation of 60 s
  takes minutes, so the baseline is timed on ``--baseline-seconds`` of the drive, scaled to
  60 s (the simulation's cost is linear in its length), times the number of simulations the
  compiled fit needed (a plain least_squares with its 2-point Jacobian needs no fewer). The
  ratio is baseline / compiled;
- the same fit with a single start on one process (``starts: 1, workers: 1``: the fit before
  the search) and the ratio of the search's time to it;
- the matrix of test/fit_matrix.py (``--matrix N``, its first N cases; 0: skipped), each case
  fitted from the default start as pfh-fit fits it: the hits, the misses the verdict did not
  flag, the coverage of the 95 % intervals and the wall time per recording;
- the fit's memory (``--rss N``, 10^6 samples; ``--memory-only``: that alone): the peak
  RSS and the fit's own (over the RSS before it) against the samples' size, within
  ``jacobian_budget`` and with the Jacobian of every sample, and its growth from N/10 samples.

    .venv/bin/python bench/bench_fit.py [--baseline-seconds 2] [--matrix 24] [--memory-only]
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import math
import multiprocessing
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from pfh_ros.analysis import fit as fitting
from pfh_ros.config import config_path
from pfh_ros.model.nonideal import NonidealModel
from pfh_ros.model.params import load_params
from pfh_ros.waveform.identification import IdentifySettings, identification_drive

NOISE = np.array([2e-9, 1e-8, 1e-6])
START = {
    "d33": 0.9,
    "flexure_gain": 1.05,
    "hydraulic_gain": 0.95,
    "bouc_wen_alpha": 1.15,
    "bouc_wen_beta": 1.2,
    "bouc_wen_gamma": 0.8,
    "output_piston_mass": 0.85,
    "seal_viscous_friction": 1.2,
    "seal_coulomb_friction": 0.75,
    "creep_per_decade": 0.7,
}
RATE = 1000.0
#: The issue's goal for the fit with the search (s, wall, on two cores).
GOAL_WALL_S = 30.0


def record(params, voltage, seed):
    model = NonidealModel(params)
    trajectory = model.discretise(1.0 / RATE).simulate(voltage, model.rest_state(voltage[0]))
    noise = np.random.default_rng(seed).normal(size=(voltage.size, 3)) * NOISE
    return fitting.Samples(
        voltage,
        np.arange(voltage.size),
        trajectory.stages.position + noise,
        ("psa", "apa", "pha"),
        1.0 / RATE,
        f"preset, seed {seed}",
    )


def cpu_seconds() -> float:
    """CPU time of this process and of its children that have ended (the search's workers)."""
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


def _matrix_case(seed: int) -> dict:
    import fit_matrix

    wall, cpu = time.perf_counter(), time.process_time()
    r = fit_matrix.run(fit_matrix.case(seed), fitting.FitSettings.load().replace(workers=1))
    r["wall_s"], r["cpu_s"] = time.perf_counter() - wall, time.process_time() - cpu
    return r


def matrix(count: int) -> dict:
    """The first ``count`` cases of test/fit_matrix.py, each fitted from the default start as
    pfh-fit does, two at a time (each on one process, as test_fit_matrix.py runs them): hits,
    flagged misses, false alarms, coverage and the time per recording."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "test"))
    import fit_matrix

    context = multiprocessing.get_context("fork")
    wall = time.perf_counter()
    with concurrent.futures.ProcessPoolExecutor(2, mp_context=context) as pool:
        results = []
        for r in pool.map(_matrix_case, range(count)):
            results.append(r)
            print(
                f"case {r['case']:2d} {r['excitation']:<15} "
                f"{'coloured' if r['coloured'] else 'white':<9}"
                f"friction {'on ' if r['friction'] else 'off'}  verdict {r['verdict']:<11}"
                f"misses {','.join(r['misses']) or '-':<30} {r['wall_s']:.1f} s wall, "
                f"{r['cpu_s']:.1f} s CPU",
                flush=True,
            )
    wall = time.perf_counter() - wall
    pairs = [ok for r in results for _, ok, _ in r["covered"]]
    return {
        "cases": count,
        "hits": sum(not r["misses"] for r in results),
        "misses": {r["case"]: r["misses"] for r in results if r["misses"]},
        "unflagged_misses": sum(bool(r["misses"]) and r["verdict"] == "ok" for r in results),
        "false_alarms": sum(not r["misses"] and r["verdict"] != "ok" for r in results),
        "coverage": sum(pairs) / max(len(pairs), 1),
        "pairs": len(pairs),
        "wall_s": wall,
        "wall_s_per_recording": sum(r["wall_s"] for r in results) / max(count, 1),
        "cpu_s_per_recording": sum(r["cpu_s"] for r in results) / max(count, 1),
        "seconds_per_recording": fit_matrix.excitation("identification", 0).size / fit_matrix.RATE,
    }


def compiled() -> int:
    """Specialisations numba holds of the model's kernel (compiled or loaded from its cache)."""
    from pfh_ros.model.nonideal import hysteresis, kernel

    functions = [f for m in (kernel, hysteresis) for f in vars(m).values()]
    return sum(len(f.signatures) for f in functions if hasattr(f, "signatures"))


def rss_child(samples: int, budget: float) -> None:
    """In a fresh process: fit ``samples`` samples of the identification drive repeated
    (the realistic preset without the seal's friction, the linear model, one start, a few
    evaluations: the peak comes with the first Jacobian) and print, as JSON, the samples' own
    size, the RSS before the fit, the peak RSS during it (the high-water mark reset before
    it, where Linux lets /proc/self/clear_refs do so) and the kernel's specialisations
    compiled during the fit (the truth's prediction before it compiles the kernel the fit
    runs: JIT memory, not the samples', is no part of the fit's)."""
    true = load_params(config_path("actuator_realistic.yaml")).replace(seal_coulomb_friction=0.0)
    voltage = np.resize(identification_drive(IdentifySettings.load()), samples)
    s = fitting.Samples(
        voltage, np.arange(samples), np.zeros((samples, 3)), ("psa", "apa", "pha"), 1e-3, "rss"
    )
    s.measured = fitting.predict(true, s, "zoh")
    s.measured += np.random.default_rng(0).normal(size=s.measured.shape) * NOISE
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")  # the peak RSS (VmHWM, ru_maxrss) reset to the RSS now
        reset = True
    except OSError:
        reset = False
    with open("/proc/self/statm") as f:  # the resident set now (pages), not its peak so far
        before = int(f.read().split()[1]) * resource.getpagesize()
    kernels = compiled()
    settings = fitting.FitSettings.load().replace(
        starts=1, workers=1, max_evaluations=3, jacobian_budget=budget
    )
    fitting.fit(s, true.replace(d33=0.9 * true.d33), "linear", settings)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    size = voltage.nbytes + s.index.nbytes + s.measured.nbytes
    print(
        json.dumps(
            {
                "samples_bytes": size,
                "before_bytes": before,
                "peak_bytes": peak,
                "peak_reset": reset,
                "compiled_in_fit": compiled() - kernels,
            }
        )
    )


def rss(samples: int, budget: float) -> dict:
    """:func:`rss_child` in a subprocess, with the fit's own bytes (its peak over the RSS
    before it) as ``fit_bytes``."""
    out = subprocess.run(
        [sys.executable, __file__, "--rss-child", str(samples), str(budget)],
        capture_output=True,
        text=True,
        check=True,
    )
    m = json.loads(out.stdout.strip().splitlines()[-1])
    m["fit_bytes"] = m["peak_bytes"] - m["before_bytes"]
    return m


def memory(samples: int, budget: float) -> dict:
    """The fit's memory at ``samples`` (within ``budget`` and with the Jacobian of every
    sample) and, within the budget, its growth from a tenth of them, printed."""
    out = {}
    for name, limit in (("budget", budget), ("every sample", 1e9)):
        m = out[name] = rss(samples, limit)
        print(
            f"memory, {samples} samples ({m['samples_bytes'] / 1e6:.0f} MB of samples), "
            f"Jacobian of {name}: peak RSS {m['peak_bytes'] / 1e6:.0f} MB, the fit's "
            f"{m['fit_bytes'] / 1e6:.0f} MB = {m['fit_bytes'] / m['samples_bytes']:.1f} times "
            f"the samples (peak {'reset' if m['peak_reset'] else 'not reset'} before the fit; "
            f"{m['compiled_in_fit']} kernel specialisations compiled during it)"
        )
    small = out["tenth"] = rss(samples // 10, budget)
    grew = out["budget"]["fit_bytes"] - small["fit_bytes"]
    more = out["budget"]["samples_bytes"] - small["samples_bytes"]
    print(
        f"memory from {samples // 10} to {samples} samples, Jacobian of budget: the fit's "
        f"{small['fit_bytes'] / 1e6:.0f} -> {out['budget']['fit_bytes'] / 1e6:.0f} MB, "
        f"{grew / 1e6:.0f} MB more for {more / 1e6:.0f} MB more samples = {grew / more:.1f} "
        "times"
    )
    print(f"load average {' '.join(f'{x:.1f}' for x in os.getloadavg())} (1, 5, 15 min)")
    return out


def python_simulation_seconds(seconds: float) -> float:
    """Wall time of a pure-Python simulation of the preset over ``seconds`` of the drive."""
    code = (
        "import time, numpy as np\n"
        "from pfh_ros.config import config_path\n"
        "from pfh_ros.model.params import load_params\n"
        "from pfh_ros.analysis.fit import Samples, predict\n"
        "from pfh_ros.waveform.identification import identification_drive, "
        "IdentifySettings\n"
        f"v = identification_drive(IdentifySettings.load())[: int({seconds} * 1000)]\n"
        "p = load_params(config_path('actuator_realistic.yaml'))\n"
        "s = Samples(v, np.arange(v.size), np.zeros((v.size, 3)), ('psa', 'apa', 'pha'), "
        "1e-3, '')\n"
        "t = time.perf_counter(); predict(p, s, 'zoh'); print(time.perf_counter() - t)\n"
    )
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    return float(out.stdout.strip())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--baseline-seconds", type=float, default=2.0)
    parser.add_argument("--json", action="store_true", help="also print the figures as JSON")
    parser.add_argument(
        "--matrix", type=int, default=24, metavar="N", help="matrix cases to fit (0: none)"
    )
    parser.add_argument(
        "--rss", type=int, default=10**6, metavar="N", help="samples of the memory fit (0: none)"
    )
    parser.add_argument("--rss-child", nargs=2, help=argparse.SUPPRESS)
    parser.add_argument(
        "--memory-only", action="store_true", help="only the memory fits of --rss, printed"
    )
    args = parser.parse_args()
    if args.rss_child:
        rss_child(int(args.rss_child[0]), float(args.rss_child[1]))
        return
    if args.memory_only:
        memory(args.rss, fitting.FitSettings.load().jacobian_budget)
        return
    settings = fitting.FitSettings.load()
    true = load_params(config_path("actuator_realistic.yaml"))
    drive = identification_drive(IdentifySettings.load())[: int(60 * RATE)]
    t = np.arange(int(15 * RATE)) / RATE
    held_out = np.where(
        t < 10.0, 75.0 - 75.0 * np.cos(2 * np.pi * t), 75.0 - 20.0 * np.sin(2 * np.pi * 15 * t)
    )
    samples, other = record(true, drive, 1), record(true, held_out, 2)
    changes = {k: getattr(true, k) * f for k, f in START.items()}
    changes["output_piston_diameter"] = true.input_piston_diameter / math.sqrt(
        changes["hydraulic_gain"]
    )
    base = true.replace(**changes)
    results = {}
    single = settings.replace(starts=1, workers=1)
    for name, model, how in (
        ("bouc_wen", "bouc_wen", settings),
        ("single", "bouc_wen", single),
        ("linear", "linear", settings),
    ):
        wall, cpu = time.perf_counter(), cpu_seconds()
        result = fitting.fit(samples, base, model, how, creep=True, friction=True)
        wall, cpu = time.perf_counter() - wall, cpu_seconds() - cpu
        results[name] = (result, wall, cpu, result.holdout(other, settings))
    result, wall, cpu, holdout = results["bouc_wen"]
    print(f"fit of {drive.size / RATE:g} s at {RATE:g} Hz, realistic preset with noise")
    print(f"{'parameter':<24}{'fitted':>14}{'preset':>14}{'error %':>10}  within 2 %")
    within = {}
    for e in result.estimates:
        if not hasattr(true, e.name) or not e.determined:
            continue
        expected = getattr(true, e.name)
        error = 100.0 * (e.value / expected - 1.0)
        within[e.name] = abs(error) <= 2.0
        print(f"{e.name:<24}{e.value:>14.6g}{expected:>14.6g}{error:>10.3f}  {within[e.name]}")
    print(f"{'held-out RMS':<24}{'bouc_wen':>14}{'linear':>14}  (% of stroke)")
    for stage in samples.stages:
        print(
            f"{stage:<24}{holdout[stage]['percent_of_stroke']:>14.4f}"
            f"{results['linear'][3][stage]['percent_of_stroke']:>14.4f}"
        )
    per_sim = python_simulation_seconds(args.baseline_seconds) * 60.0 / args.baseline_seconds
    baseline = per_sim * result.evaluations
    print(
        f"fit time: {wall:.1f} s wall, {cpu:.1f} s CPU, {result.evaluations} simulations; "
        f"baseline (pure-Python simulation, scaled from {args.baseline_seconds:g} s): "
        f"{per_sim:.1f} s per simulation, {baseline:.0f} s; ratio {baseline / wall:.0f} (wall), "
        f"{baseline / cpu:.0f} (CPU)"
    )
    _, single_wall, single_cpu, _ = results["single"]
    search = result.check["search"]
    minima = ", ".join(f"{p['cost']:.6g}" for p in search["polished"])
    print(
        f"verdict {result.check['verdict']}; search: {search['starts']} starts, minima "
        f"{minima}, largest relative spread "
        f"{search['largest_relative_spread']:.3g}; against the single-start fit (starts 1, "
        f"workers 1: {single_wall:.1f} s wall, {single_cpu:.1f} s CPU): "
        f"{wall / single_wall:.2f} (wall), {cpu / single_cpu:.2f} (CPU)"
    )
    print(
        f"goal: at most {GOAL_WALL_S:g} s wall for {drive.size / RATE:g} s at {RATE:g} Hz on two "
        f"cores: {wall:.1f} s ({'met' if wall <= GOAL_WALL_S else 'not met'}); its CPU time "
        f"over two cores {cpu / 2:.1f} s, the wall a quiet machine could reach at best"
    )
    print(f"load average {' '.join(f'{x:.1f}' for x in os.getloadavg())} (1, 5, 15 min)")
    figures_memory = memory(args.rss, settings.jacobian_budget) if args.rss else {}
    figures = matrix(args.matrix) if args.matrix else None
    if figures:
        print(
            f"matrix: {figures['hits']} of {figures['cases']} within the tolerances "
            f"(misses {figures['misses'] or 'none'}), {figures['unflagged_misses']} misses "
            f"with verdict ok, {figures['false_alarms']} false alarms; coverage of the 95 % "
            f"intervals {100 * figures['coverage']:.1f} % of {figures['pairs']} pairs; "
            f"{figures['wall_s']:.0f} s wall on two processes, per recording of "
            f"{figures['seconds_per_recording']:g} s {figures['wall_s_per_recording']:.1f} s "
            f"wall, {figures['cpu_s_per_recording']:.1f} s CPU; load average "
            f"{' '.join(f'{x:.1f}' for x in os.getloadavg())}"
        )
    if args.json:
        print(
            json.dumps(
                {
                    "single_start_wall_s": single_wall,
                    "single_start_cpu_s": single_cpu,
                    "matrix": figures,
                    "memory": figures_memory,
                    "within_2_percent": {k: bool(v) for k, v in within.items()},
                    "holdout_percent_of_stroke": {
                        m: {s: r[3][s]["percent_of_stroke"] for s in samples.stages}
                        for m, r in results.items()
                    },
                    "fit_wall_s": wall,
                    "fit_cpu_s": cpu,
                    "simulations": result.evaluations,
                    "baseline_s": baseline,
                }
            )
        )


if __name__ == "__main__":
    main()
