"""Statistics of a Turing test (the paper's Table 1 and a little more).

Per driving mode the judgements counted are those of the real clips and of that mode's
synthetic clips, as in the paper (each mode's test had as many real as synthetic
sequences). % correct is tested against chance with Pearson's χ² on (correct, wrong)
against (n/2, n/2); the 95% interval is Wilson's score interval.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Sequence

import numpy as np
from scipy import stats

__all__ = ["wilson_interval", "chi2_vs_chance", "fleiss_kappa", "proportion", "summarise"]


def wilson_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion ``k / n``; ``(nan, nan)`` if n = 0."""
    if n == 0:
        return math.nan, math.nan
    z = float(stats.norm.ppf(0.5 + confidence / 2))
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    lo = 0.0 if k == 0 else max(0.0, centre - half)
    hi = 1.0 if k == n else min(1.0, centre + half)
    return lo, hi


def chi2_vs_chance(k: int, n: int) -> tuple[float, float]:
    """χ² statistic and p-value of ``k`` correct of ``n`` against 50/50 (1 d.o.f.)."""
    if n == 0:
        return math.nan, math.nan
    r = stats.chisquare([k, n - k], [n / 2, n / 2])
    return float(r.statistic), float(r.pvalue)


def proportion(k: int, n: int) -> dict:
    """``{"n", "correct", "pct", "ci_low", "ci_high", "chi2", "p"}`` (pct and CI in %)."""
    lo, hi = wilson_interval(k, n)
    chi2, p = chi2_vs_chance(k, n)
    return {"n": n, "correct": k, "pct": 100 * k / n if n else math.nan,
            "ci_low": 100 * lo, "ci_high": 100 * hi, "chi2": chi2, "p": p}


def fleiss_kappa(counts: np.ndarray) -> float:
    """Fleiss' κ of agreement between raters; items may have different numbers of raters.

    Parameters
    ----------
    counts : ndarray, shape (n_items, n_categories)
        How many raters put each item in each category. Items rated fewer than twice are
        ignored.

    Returns
    -------
    kappa : float
        1 for perfect agreement, 0 for chance agreement, ``nan`` when undefined.
    """
    counts = np.asarray(counts, dtype=np.float64)
    n_i = counts.sum(axis=1)
    counts, n_i = counts[n_i >= 2], n_i[n_i >= 2]
    if len(counts) == 0:
        return math.nan
    p_i = ((counts * counts).sum(axis=1) - n_i) / (n_i * (n_i - 1))
    p_bar = p_i.mean()
    p_j = counts.sum(axis=0) / n_i.sum()
    p_e = (p_j * p_j).sum()
    if p_e >= 1:
        return math.nan
    return float((p_bar - p_e) / (1 - p_e))


def summarise(answers: Iterable[dict], modes: Sequence[str]) -> dict:
    """Per-mode, per-kind and per-viewer statistics of a list of answers.

    Parameters
    ----------
    answers : iterable of dict
        Rows of :meth:`AnswerStore.answers`: ``viewer``, ``clip``, ``answer``, ``real``,
        ``mode``, ``correct``, ``watched``.
    modes : sequence of str

    Returns
    -------
    dict
        ``modes``: per mode, :func:`proportion` of real + that mode's judgements, plus
        ``synthetic`` (that mode's clips judged synthetic) and ``n_viewers``;
        ``real``: real clips judged real; ``viewers``: per viewer, overall and per mode;
        ``agreement``: Fleiss' κ over clips, and a χ² test of whether viewers differ in
        accuracy; ``n_answers``, ``n_viewers``, ``n_unwatched``.
    """
    rows = list(answers)
    real = [r for r in rows if r["real"]]
    out: dict = {"n_answers": len(rows), "n_viewers": len({r["viewer"] for r in rows}),
                 "n_unwatched": sum(1 for r in rows if r.get("watched") == 0),
                 "real": proportion(sum(r["correct"] for r in real), len(real)),
                 "modes": {}, "viewers": {}}
    for m in modes:
        syn = [r for r in rows if r["mode"] == m]
        both = real + syn
        d = proportion(sum(r["correct"] for r in both), len(both))
        d["synthetic"] = proportion(sum(r["correct"] for r in syn), len(syn))
        d["n_viewers"] = len({r["viewer"] for r in both})
        out["modes"][m] = d
    by_viewer: dict[str, list[dict]] = defaultdict(list)
    for r in rows:
        by_viewer[r["viewer"]].append(r)
    for v, vr in by_viewer.items():
        d = proportion(sum(r["correct"] for r in vr), len(vr))
        d["modes"] = {}
        for m in modes:
            sel = [r for r in vr if r["real"] or r["mode"] == m]
            d["modes"][m] = 100 * sum(r["correct"] for r in sel) / len(sel) if sel else math.nan
        out["viewers"][v] = d
    out["agreement"] = _agreement(rows, by_viewer)
    return out


def _agreement(rows: list[dict], by_viewer: dict[str, list[dict]]) -> dict:
    per_clip: dict[str, list[int]] = defaultdict(lambda: [0, 0])
    for r in rows:
        per_clip[r["clip"]][0 if r["answer"] == "real" else 1] += 1
    kappa = fleiss_kappa(np.array(list(per_clip.values()))) if per_clip else math.nan
    table = np.array([[sum(r["correct"] for r in vr), sum(not r["correct"] for r in vr)]
                      for vr in by_viewer.values()])
    chi2 = p = math.nan
    if len(table) >= 2 and np.all(table.sum(axis=0) > 0):
        res = stats.chi2_contingency(table, correction=False)
        chi2, p = float(res.statistic), float(res.pvalue)
    pcts = [100 * t[0] / t.sum() for t in table] if len(table) else []
    return {"fleiss_kappa": kappa,
            "viewer_pct_mean": float(np.mean(pcts)) if pcts else math.nan,
            "viewer_pct_sd": float(np.std(pcts, ddof=1)) if len(pcts) > 1 else math.nan,
            "viewers_differ_chi2": chi2, "viewers_differ_p": p}
