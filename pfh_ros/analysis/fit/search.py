"""The search for the global minimum: seeded starts screened, the best polished beside the
configured start, on several processes.

The starts are a Latin hypercube (seeded, so that a fit is repeatable) over the quantities
whose wrong start leads the local solver astray: the hysteresis shape, the seal's friction,
the creep and the load mode, each across the range in :data:`SPREAD`; the static chain of each
is scaled onto the data by linear least squares (:meth:`Problem.rescaled`). Each start costs
three simulations to screen; the configured start and the best of the others are polished by
:func:`scipy.optimize.least_squares` at once, one process each, and the lower minimum wins. What
was tried is reported: each start, the cost it screened at, the minima reached and how far
apart their parameters lie.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np
from scipy import optimize
from scipy.stats import qmc

from pfh_ros.analysis.fit.problem import Problem

#: How a seeded start draws a quantity: ``("value", low, high)`` uniform between the values,
#: ``("log", low, high)`` log-uniform between these multiples of the configured start,
#: ``("share", low, high)`` a fraction of the drawn Bouc-Wen beta + gamma.
SPREAD: dict[str, tuple[str, float, float]] = {
    "bouc_wen_alpha": ("value", 0.05, 0.8),
    "bouc_wen_beta_plus_gamma": ("log", 0.1, 10.0),
    "bouc_wen_beta_minus_gamma": ("share", 0.0, 1.0),
    "pi_hysteretic_fraction": ("value", 0.05, 0.8),
    "seal_coulomb_friction": ("log", 0.2, 5.0),
    "creep_per_decade": ("value", 0.0, 0.05),
    "output_piston_mass": ("log", 0.3, 3.0),
    "seal_viscous_friction": ("log", 0.2, 5.0),
}


class _Lent(np.ndarray):
    """The Jacobian lent to ``least_squares``, written in place at each point it asks for.

    scipy 1.17's ``VectorFunction.jac`` hands the solver a copy of each Jacobian it is given
    (``return self.J.astype(self.J.dtype)``, scipy/optimize/_differentiable_functions.py),
    ``least_squares`` keeps the first as ``J0`` to the end and the solver its own copy of the
    latest: with the one being made, four Jacobian-sized arrays where one holds (96 MB at
    ``jacobian_budget``). Its ``astype`` to its own dtype is the array itself; arithmetic on it
    gives plain arrays. The solver asks for a Jacobian at each new point only, and reads the
    previous one no more (trf.py's ``J = jac(x)``)."""

    __array_priority__ = -1.0

    def __array_wrap__(
        self, array: np.ndarray, context: Any = None, return_scalar: bool = False
    ) -> Any:
        plain = array.view(np.ndarray)
        return plain[()] if return_scalar else plain

    def astype(self, dtype: Any, *args: Any, **kwargs: Any) -> np.ndarray:
        if np.dtype(dtype) == self.dtype and not args and not kwargs:
            return self
        return np.asarray(self).astype(dtype, *args, **kwargs)


def solve(problem: Problem, x0: np.ndarray) -> optimize.OptimizeResult:
    """Bounded least squares (trust-region reflective) from ``x0``; the result carries the
    simulations it took as ``evaluations``, and not the Jacobian (the intervals take their
    own, by central differences). With the holds' levels free (``problem.pieces``, the
    search's problem with friction) to ``search_tolerance``: the polish with the levels given
    back follows at ``tolerance``, and the intervals are taken at its minimum."""
    settings = problem.settings
    tol = settings.search_tolerance if problem.pieces else settings.tolerance
    before = problem.evaluations
    low, high = problem.bounds
    lent = np.empty((problem.rows * problem.offsets, low.size)).view(_Lent)
    result = optimize.least_squares(
        problem.residual,
        np.clip(x0, low, high),
        jac=lambda x: problem.jacobian(x, out=lent),
        bounds=(low, high),
        method="trf",
        x_scale=1.0,
        xtol=tol,
        ftol=tol,
        gtol=tol,
        max_nfev=settings.max_evaluations,
    )
    result.evaluations = problem.evaluations - before
    del result.jac
    return result


def seeded_starts(problem: Problem, count: int, seed: int) -> list[np.ndarray]:
    """``count`` starting vectors (before :meth:`Problem.rescaled`) of the Latin hypercube."""
    names = [f.name for f in problem.free]
    drawn = [n for n in names if n in SPREAD]
    base = problem.configured()
    if count < 1 or not drawn:
        return []
    cube = qmc.LatinHypercube(d=len(drawn), seed=seed).random(count)
    out = []
    for row in cube:
        x = base.copy()
        for name, u in sorted(zip(drawn, row, strict=True), key=lambda p: SPREAD[p[0]][0]):
            i = names.index(name)
            f = problem.free[i]
            kind, low, high = SPREAD[name]
            if kind == "value":
                value = low + u * (high - low)
            elif kind == "log":
                value = f.start * low * (high / low) ** u
            else:
                plus = names.index("bouc_wen_beta_plus_gamma")
                value = (low + u * (high - low)) * problem.free[plus].scale * x[plus]
            x[i] = min(max(value, f.lower), f.upper) / f.scale
        out.append(x)
    return out


def _screen(problem: Problem, x: np.ndarray) -> tuple[np.ndarray, float]:
    start = problem.rescaled(x)
    r = problem.residual(start)
    return start, float(0.5 * r @ r) if np.all(np.isfinite(r)) else np.inf


def _polish(problem: Problem, x: np.ndarray) -> optimize.OptimizeResult:
    return solve(problem, x)


def _pool(workers: int) -> concurrent.futures.Executor | None:
    if workers < 2:
        return None
    methods = multiprocessing.get_all_start_methods()
    context = multiprocessing.get_context("fork" if "fork" in methods else None)
    return concurrent.futures.ProcessPoolExecutor(workers, mp_context=context)


def _map(
    pool: concurrent.futures.Executor | None,
    function: Callable[..., Any],
    problem: Problem,
    items: Iterable[np.ndarray],
) -> list[Any]:
    items = list(items)
    if pool is None:
        return [function(problem, x) for x in items]
    return list(pool.map(function, [problem] * len(items), items))


def search(problem: Problem, starts: int, workers: int, seed: int = 0) -> tuple[Any, dict]:
    """The best minimum of the configured start and the best of ``starts - 1`` seeded ones;
    beside it what was tried (the report's ``search``)."""
    before = problem.evaluations
    first = problem.start()
    seeded = seeded_starts(problem, starts - 1, seed)
    pool = _pool(workers)
    try:
        screened = _map(pool, _screen, problem, seeded)
        order = sorted(range(len(screened)), key=lambda k: screened[k][1])
        chosen = [first] + [screened[k][0] for k in order[:1]]
        minima = _map(pool, _polish, problem, chosen)
    finally:
        if pool is not None:
            pool.shutdown()
    # Counted afresh: in this process the screens count one simulation of three, the polishes
    # all of theirs; in workers none.
    problem.evaluations = before + 2 + 3 * len(seeded) + sum(m.evaluations for m in minima)
    best = min(range(len(minima)), key=lambda k: minima[k].cost)
    values = [problem.values(m.x) for m in minima]
    spread = {
        n: float(max(abs(v[n] - values[best][n]) for v in values) / abs(values[best][n]))
        for n in values[best]
        if values[best][n] != 0.0
    }
    tried = {
        "starts": 1 + len(seeded),
        "seed": seed,
        "screened_costs": [float(c) for _, c in screened],
        "polished": [
            {
                "start": "configured" if k == 0 else f"seeded {order[k - 1]}",
                "cost": float(m.cost),
                "evaluations": int(m.evaluations),
                "values": values[k],
            }
            for k, m in enumerate(minima)
        ],
        "chosen": best,
        "largest_relative_spread": max(spread.values(), default=0.0),
    }
    return minima[best], tried


__all__ = ["SPREAD", "search", "seeded_starts", "solve"]
