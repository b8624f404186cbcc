"""What the 1D study's numbers show, in sentences: the findings ``nvs-oned``'s report
(:mod:`nvsbench.bench.oned.report`) prints under its tables, computed from the headline means
(:func:`nvsbench.bench.oned.headline`) and the SIGMA_FLOOR rows, never written by hand."""

from __future__ import annotations

import numpy as np
import pandas as pd

# "Falls with N": the mean error at the largest N is at least this factor below the smallest N's.
# Far above the seed-to-seed noise of a mean over the study's seeds, so noise alone does not
# pass; a factor this large over the table's budgets is what convergence looks like there.
FALLS_FACTOR = 2.0


def _mean_at(h: pd.DataFrame, scene: str, est: str, n: int) -> float | None:
    """The headline mean of ``est`` on ``scene`` at budget ``n`` (None where it did not run)."""
    r = h[(h["scene"] == scene) & (h["estimator"] == est) & (h["n"] == n)]
    v = float(r["mean"].iloc[0]) if len(r) else np.nan
    return v if np.isfinite(v) else None


def trend(first: float, last: float) -> str:
    """``"falls"`` / ``"grows"`` when ``last`` is :data:`FALLS_FACTOR` below / above ``first``,
    else ``"flat"``."""
    if last * FALLS_FACTOR <= first:
        return "falls"
    if last >= first * FALLS_FACTOR:
        return "grows"
    return "flat"


def gradient_findings(h: pd.DataFrame, scenes, ns, order) -> list[str]:
    """Per scene, from the headline means ``h``: which estimator has the lowest error at the
    largest N (and how far below the next it is), and whose error falls with N and whose not."""
    lines = []
    lo, hi = int(ns[0]), int(ns[-1])
    for scene in map(str, scenes):
        at_hi = {e: v for e in order if (v := _mean_at(h, scene, e, hi)) is not None}
        if not at_hi:
            continue
        ranked = sorted(at_hi, key=at_hi.get)
        best = ranked[0]
        text = f"- {scene}: lowest at N={hi}: {best} ({at_hi[best]:.3g})"
        if len(ranked) > 1:
            nxt = ranked[1]
            ratio = at_hi[nxt] / max(at_hi[best], 1e-300)
            text += f", {ratio:.3g}× below the next, {nxt} ({at_hi[nxt]:.3g})"
        if lo < hi:
            kinds: dict[str, list[str]] = {"falls": [], "flat": [], "grows": []}
            for e in order:
                first, last = _mean_at(h, scene, e, lo), _mean_at(h, scene, e, hi)
                if first is not None and last is not None:
                    kinds[trend(first, last)].append(e)
            text += f"; from N={lo} to N={hi} it falls by {FALLS_FACTOR:g}× or more for "
            rest = kinds["flat"] + kinds["grows"]
            if not rest:
                text += "every estimator"
            else:
                text += f"{', '.join(kinds['falls']) or 'none'}; not for {', '.join(rest)}"
        lines.append(text + ".")
    return lines


def gap_term_finding(h: pd.DataFrame, scenes, ns) -> list[str]:
    """Where ours_unbiased's density-gradient error does not fall with N but that of
    ours_unbiased_dj (the same plus the analytic ΔJ) does: there ΔJ is what was missing."""
    lo, hi = int(ns[0]), int(ns[-1])
    if lo >= hi or not {"ours_unbiased", "ours_unbiased_dj"} <= set(h["estimator"]):
        return []
    fixed = []
    for scene in map(str, scenes):
        trends = []
        for e in ("ours_unbiased", "ours_unbiased_dj"):
            first, last = _mean_at(h, scene, e, lo), _mean_at(h, scene, e, hi)
            trends.append(None if first is None or last is None else trend(first, last))
        if trends[0] != "falls" and trends[1] == "falls":
            fixed.append(scene)
    if not fixed:
        return [
            f"No profile here where ours_unbiased's error fails to fall from N={lo} to N={hi} "
            "and ours_unbiased_dj's falls.",
            "",
        ]
    return [
        f"On {', '.join(fixed)} ours_unbiased's error does not fall from N={lo} to N={hi} and "
        "ours_unbiased_dj's does: adding ΔJ is what makes the pointwise gradient converge there.",
        "",
    ]


def floor_findings(fdf: pd.DataFrame, train_max_n: int) -> list[str]:
    """What the SIGMA_FLOOR table shows, from its own rows (train mode): whether the floors
    agree at the summary tables' budgets (N ≤ ``train_max_n``: their means within twice the largest
    standard error), whose error falls from the smallest to the largest N (each floor, and each
    estimator without IFT), and the largest seed spread."""
    train = fdf[fdf["mode"] == "train"]
    g = train.groupby(["estimator", "floor", "n"], dropna=False)["grad_error"]
    s = g.agg(["mean", "std", "count"]).reset_index()
    ns = sorted(set(int(n) for n in s["n"]))
    floors = s[s["floor"].notna()]
    lines = []
    low = floors[floors["n"] <= train_max_n]
    if len(low):
        agree = all(
            k["mean"].max() - k["mean"].min() <= 2 * (k["std"] / np.sqrt(k["count"])).max()
            for _, k in low.groupby("n")
        )
        span = f"{low['mean'].min():.3g}–{low['mean'].max():.3g}"
        lines.append(
            f"At N ≤ {train_max_n} (the summary tables' budgets) every floor gives the same error "
            f"at each N ({span} over those N; within twice the standard error over seeds)."
            if agree
            else f"At N ≤ {train_max_n} the floors' errors differ ({span})."
        )
    falls, not_falls = [], []
    for (est, floor), k in s.groupby(["estimator", "floor"], dropna=False):
        k = k.set_index("n")["mean"]
        if ns[0] < ns[-1] and ns[0] in k.index and ns[-1] in k.index:
            label = f"{est} (no IFT)" if np.isnan(floor) else f"floor {floor:g}"
            first, last = float(k[ns[0]]), float(k[ns[-1]])
            words = f"{label} ({first:.3g} → {last:.3g})"
            (falls if trend(first, last) == "falls" else not_falls).append(words)
    if falls or not_falls:
        lines.append(
            f"From N={ns[0]} to N={ns[-1]} the error falls by {FALLS_FACTOR:g}× or more for "
            f"{', '.join(falls) or 'none'}; not for {', '.join(not_falls) or 'none'}."
        )
    if s["std"].notna().any():
        w = s.loc[s["std"].idxmax()]
        label = f"{w['estimator']} (no IFT)" if np.isnan(w["floor"]) else f"floor {w['floor']:g}"
        lines.append(
            f"The largest seed spread: std {w['std']:.2g} around a mean of {w['mean']:.3g} at "
            f"N={int(w['n'])}, {label}."
        )
    return lines + ["", "Why SIGMA_FLOOR stays what it is: docs/design.md §5 (Gradients).", ""]


__all__ = ["FALLS_FACTOR", "trend", "gradient_findings", "gap_term_finding", "floor_findings"]
