"""The seeded matrix of test/fit_matrix.py fitted from the default start: the identifiable
parameters within 2 % of the truth (the Coulomb friction within 15 %) in at least 23 of the 24
recordings, every miss flagged by the verdict, and the truth inside the 95 % interval for at
least 90 % of the (case, parameter) pairs. The recordings' cases run two at a time (each fit on
one process), which is what the fit's two workers would do with one recording; the cases with
friction, which take longest, first."""

import concurrent.futures
import multiprocessing

import fit_matrix
import pytest

from pfh_ros.analysis import fit as fitting

CASES = 24


def run_case(seed: int) -> dict:
    return fit_matrix.run(fit_matrix.case(seed), fitting.FitSettings.load().replace(workers=1))


@pytest.mark.slow
def test_the_matrix_finds_the_truth_from_the_default_start_or_says_it_did_not():
    context = multiprocessing.get_context("fork")
    order = sorted(range(CASES), key=lambda seed: not fit_matrix.case_has_friction(seed))
    with concurrent.futures.ProcessPoolExecutor(2, mp_context=context) as pool:
        results = sorted(pool.map(run_case, order), key=lambda r: r["case"])
    for r in results:  # shown with -s: what each case gave
        inside = sum(ok for _, ok, _ in r["covered"])
        print(r["case"], r["excitation"], r["coloured"], r["friction"], r["verdict"],
              r["misses"], f"{inside}/{len(r['covered'])}", round(r["seconds"], 1),
              r["evaluations"])  # fmt: skip
    misses = [r for r in results if r["misses"]]
    assert len(results) - len(misses) >= 23, [(r["case"], r["misses"]) for r in misses]
    unflagged = [(r["case"], r["misses"]) for r in misses if r["verdict"] == "ok"]
    assert not unflagged, unflagged
    pairs = [covered for r in results for _, covered, _ in r["covered"]]
    assert len(pairs) >= 6 * CASES
    assert sum(pairs) / len(pairs) >= 0.9, [
        (r["case"], name, round(z, 2)) for r in results for name, ok, z in r["covered"] if not ok
    ]
