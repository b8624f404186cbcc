"""The report's markdown tables: per-scene cells, seed means, the n_color sweep, the field ×
integrator pivot, PSNR at training times, late gains, paired comparisons, the seed study's
claims and the papers' numbers. Each takes the records' frame and returns markdown (or None
when it has nothing to show).
"""

from __future__ import annotations

import pandas as pd

from nvsbench.bench.records.results import STATUS_OK
from nvsbench.bench.report.frame import budget_swept, config_keys, pooled_per_view
from nvsbench.bench.stats import published
from nvsbench.bench.stats import verdicts as V

# Published numbers, for context only: their scenes, resolutions and budgets differ from ours.
# They live beside the fields' configs, in configs/published/ (bench/stats/published.py reads them):
# the seed study's own numbers, and each paper's mean on NeRF-synthetic (800x800, 8 scenes).
SEED_PUBLISHED = published.seed_published()
PAPERS_PUBLISHED = published.papers_published()
# A table with more body rows than this (about a screen) folds into a <details> block, which
# GitHub's markdown and the HTML page (bench/report/html.py) both render closed.
FOLD_ROWS = 30


def fold(table: str, summary: str, rows: int = FOLD_ROWS) -> list[str]:
    """A markdown table's lines, inside ``<details>`` (``summary``, with its row count) when
    it has more than ``rows`` body rows."""
    lines = [line for line in table.splitlines() if line.startswith("|")]
    rules = sum(1 for line in lines if set(line) <= set("|:- "))
    n = len(lines) - 2 * rules  # body rows of every table in it (a header above each rule)
    if n <= rows:
        return [table, ""]
    return [
        f"<details><summary>{summary} ({n} rows)</summary>",
        "",
        table,
        "",
        "</details>",
        "",
    ]


def md(df: pd.DataFrame, floatfmt=".2f") -> str:
    return df.to_markdown(index=False, floatfmt=floatfmt)


def scene_table(df: pd.DataFrame) -> str:
    """Every cell of one scene: metrics, times, evaluations, status (LPIPS where any record
    has it)."""
    cols = [
        "field",
        "integrator",
        "psnr",
        "ssim",
        "train_s",
        "render_ms",
        "color_evals",
        "density_evals",
        "steps",
        "status",
    ]
    fmt = ("", "", ".2f", ".4f", ".1f", ".1f", ".1f", ".1f", ".0f", "")
    if has_lpips(df):
        cols.insert(4, "lpips")
        fmt = fmt[:4] + (".4f",) + fmt[4:]
    order = ["field", "integrator"]
    if budget_swept(df):
        cols.insert(2, "n_color")
        fmt = fmt[:2] + (".0f",) + fmt[2:]
        order.append("n_color")
    if df.seed.nunique() > 1:
        cols.insert(len(order), "seed")
        fmt = fmt[: len(order)] + (".0f",) + fmt[len(order) :]
        order.append("seed")
    t = df.sort_values(order)[cols].rename(
        columns={
            "psnr": "PSNR",
            "ssim": "SSIM",
            "lpips": "LPIPS",
            "train_s": "train s",
            "render_ms": "render ms/img",
            "color_evals": "colour evals/ray",
            "density_evals": "density evals/ray",
        }
    )
    return t.to_markdown(index=False, floatfmt=fmt)


def has_lpips(df: pd.DataFrame) -> bool:
    """Whether any record of ``df`` carries LPIPS (its weights were on disk when it ran)."""
    return "lpips" in df and bool(df.lpips.notna().any())


def seed_mean_table(ok: pd.DataFrame) -> str | None:
    """Mean ± sample standard deviation over seeds of each configuration that ran several."""
    keys = ["field", "integrator"] + (["n_color"] if budget_swept(ok) else [])
    g = ok.groupby(keys, dropna=False)
    if int(g.seed.nunique().max()) < 2:
        return None
    t = g.agg(
        seeds=("seed", "nunique"),
        psnr=("psnr", "mean"),
        psnr_std=("psnr", "std"),
        ssim=("ssim", "mean"),
        train_s=("train_s", "mean"),
        train_s_std=("train_s", "std"),
    ).reset_index()
    t = t.rename(
        columns={
            "psnr": "PSNR mean",
            "psnr_std": "PSNR std",
            "ssim": "SSIM mean",
            "train_s": "train s mean",
            "train_s_std": "train s std",
        }
    )
    fmt = ("",) * len(keys) + (".0f", ".2f", ".2f", ".4f", ".1f", ".1f")
    return t.to_markdown(index=False, floatfmt=fmt)


def n_color_table(ok: pd.DataFrame, value: str = "psnr", floatfmt: str = ".2f") -> str:
    """``value`` of each field × integrator (rows) at each colour budget n_color (columns)."""
    p = ok.pivot_table(
        index=["field", "integrator"], columns="n_color", values=value, aggfunc="mean"
    )
    p.columns = [f"n_color={int(c)}" for c in p.columns]
    return p.reset_index().to_markdown(index=False, floatfmt=floatfmt)


def within_noise_of_best(ok: pd.DataFrame) -> set[tuple[str, str]]:
    """(field, integrator) pairs whose PSNR is within noise of their row's best integrator:
    the paired 95 % CI of the difference to the best contains 0."""
    marks = set()
    for f, g in ok.groupby("field"):
        means = g.groupby("integrator").psnr.mean()
        if len(means) < 2:
            continue
        best = means.idxmax()
        best_pv = pooled_per_view(g[g.integrator == best])
        for integ in means.index.drop(best):
            a, b = V.paired_samples(best_pv, pooled_per_view(g[g.integrator == integ]))
            if len(a) and V.compare(a, b).verdict == V.NO_DIFFERENCE:
                marks.update({(f, best), (f, integ)})
    return marks


def heat_frame(
    ok: pd.DataFrame, value: str = "psnr", per_view: str = "per_view", lower_is_better=False
) -> pd.DataFrame:
    """The field × integrator heat map's cells: ``field, integrator, psnr`` (mean over seeds),
    ``delta`` (PSNR minus the field's best integrator's, ≤ 0), ``best`` and ``tie`` (the paired
    95 % CI of the difference to the field's best contains 0, so the two are not separated),
    ``seeds``. Another metric: its column ``value`` (the frame's column of that name), its
    per-view maps in ``per_view``; with ``lower_is_better`` the best is the lowest (Δ ≥ 0)."""
    rows = []
    for f, g in ok.groupby("field"):
        means = g.groupby("integrator")[value].mean().dropna()
        if means.empty:
            continue
        best = means.idxmin() if lower_is_better else means.idxmax()
        best_pv = pooled_per_view(g[g.integrator == best], per_view)
        for integ, m in means.items():
            tie = False
            if integ != best:
                other = pooled_per_view(g[g.integrator == integ], per_view)
                a, b = V.paired_samples(best_pv, other)
                tie = bool(len(a)) and V.compare(a, b).verdict == V.NO_DIFFERENCE
            rows.append(
                {
                    "field": f,
                    "integrator": integ,
                    value: float(m),
                    "delta": float(m - means[best]),
                    "best": integ == best,
                    "tie": tie,
                    "seeds": int(g[g.integrator == integ].seed.nunique()),
                }
            )
    return pd.DataFrame(
        rows, columns=["field", "integrator", value, "delta", "best", "tie", "seeds"]
    )


def heat_table(heat: pd.DataFrame, value: str = "psnr", fmt: str = ".2f") -> str:
    """:func:`heat_frame` as markdown: a row per field, a column per integrator, each entry
    ``PSNR (Δ to the row's best)`` (or ``value``'s, formatted ``fmt``); the best in bold,
    ``≈`` where the CI cannot separate the entry from the best."""
    integs = sorted(heat.integrator.unique())
    rows = []
    for f, g in heat.groupby("field"):
        row = {"field": f}
        for r in g.to_dict("records"):
            v, d = format(r[value], fmt), format(r["delta"], "+" + fmt)
            row[r["integrator"]] = (f"**{v}**" if r["best"] else f"{v} ({d})") + (
                " ≈" if r["tie"] else ""
            )
        rows.append(row)
    t = pd.DataFrame(rows).reindex(columns=["field", *integs]).fillna("")
    return t.to_markdown(index=False, colalign=["left"] + ["right"] * len(integs))


def pivot_table(df: pd.DataFrame, value: str) -> str:
    """``value`` per field (rows) × integrator (columns): the mean, ``mean ± std`` when a
    configuration ran several seeds; PSNR entries within noise of their row's best get ≈."""
    marks = within_noise_of_best(df) if value == "psnr" else set()
    cells = {}
    for (f, integ), g in df.groupby(["field", "integrator"]):
        text = V.mean_pm_std(g[value].dropna())
        cells[(f, integ)] = text + (" ≈" if (f, integ) in marks else "")
    fields, integs = sorted(df.field.unique()), sorted(df.integrator.unique())
    rows = [{"field": f, **{i: cells.get((f, i), "") for i in integs}} for f in fields]
    return pd.DataFrame(rows).to_markdown(index=False, colalign=["left"] + ["right"] * len(integs))


def late_gain_table(ok: pd.DataFrame) -> str | None:
    """Per configuration: its steps and the PSNR its curve gained over the second half of
    them (mean ± std over seeds): near 0, the budget let it converge; large, it was still
    improving when the budget ended."""
    rows, keys = [], config_keys(ok)
    for key, g in ok.groupby(keys, dropna=False):
        gains = [V.late_gain(c) for c in g.curve]
        if any(v is None for v, _ in gains):
            continue
        row = key_row(keys, key)
        row["steps"] = max(int(c[-1]["step"]) for c in g.curve)
        row["PSNR gain over the second half (dB)"] = V.mean_pm_std([v for v, _ in gains])
        rows.append(row)
    if not rows:
        return None
    return pd.DataFrame(rows).to_markdown(index=False, disable_numparse=True)


GAIN_COLUMN = "gain over the second half (dB)"


def at_time_table(ok: pd.DataFrame, times: list[float], gains: bool = False) -> str:
    """PSNR at each training time ``T`` read from each configuration's curves (mean ± std over
    seeds); a configuration that never trained ``T`` s says so. With ``gains``, the columns of
    :func:`late_gain_table` too (steps, and the PSNR gained over their second half; – where a
    curve cannot say), so one table holds both."""
    rows, keys = [], config_keys(ok)
    for key, g in ok.groupby(keys, dropna=False):
        row = key_row(keys, key)
        for t in times:
            row[f"PSNR at {t:g} s"] = V.at_time_cell(list(g.curve), t)
        if gains:
            got = [V.late_gain(c) for c in g.curve]
            known = not any(v is None for v, _ in got)
            row["steps"] = max(int(c[-1]["step"]) for c in g.curve) if known else "–"
            row[GAIN_COLUMN] = V.mean_pm_std([v for v, _ in got]) if known else "–"
        rows.append(row)
    return pd.DataFrame(rows).to_markdown(index=False, disable_numparse=True)


def comparison_columns(c, label: str = "ΔPSNR", fmt: str = "+.2f") -> dict:
    """A :class:`~nvsbench.bench.stats.verdicts.Comparison` as table columns: pairs, ΔPSNR (or
    ``label``'s Δ, formatted ``fmt``), 95 % CI."""
    return {
        "views × seeds": c.n,
        f"{label} (A − B)": format(c.mean, fmt),
        "95% CI": f"[{c.low:{fmt}}, {c.high:{fmt}}]",
    }


def key_row(keys: list[str], key) -> dict:
    """A groupby key (a scalar for one column) as ``{column: value}``."""
    return dict(zip(keys, key if isinstance(key, tuple) else (key,), strict=True))


def paired_comparisons(ok: pd.DataFrame) -> str | None:
    """Every pair of integrators on one field and every pair of fields on one integrator:
    mean ΔPSNR over views × seeds, its paired bootstrap 95 % CI and the verdict."""
    rows = []
    for same, value, a_name, b_name, g in V.method_pairs(ok):
        other = "integrator" if same == "field" else "field"
        a, b = V.paired_samples(
            pooled_per_view(g[g[other] == a_name]),
            pooled_per_view(g[g[other] == b_name]),
        )
        if not len(a):
            continue
        c = V.compare(a, b)
        rows.append(
            {
                same: value,
                "A": a_name,
                "B": b_name,
                **comparison_columns(c),
                "A is": c.verdict,
            }
        )
    return V.pairs_table(rows)


VERDICT_MARKS = {V.BETTER: "▲", V.WORSE: "▼", V.NO_DIFFERENCE: "≈"}  # else "·": too few pairs
MARKS_LEGEND = (
    "Each entry: ΔPSNR of the row's A − the column's B [95% CI]; ▲ A better, ▼ A worse (the CI "
    "excludes 0), ≈ no significant difference, · too few views × seeds for a verdict"
)


def paired_matrices(ok: pd.DataFrame) -> str | None:
    """Every pair of :func:`paired_comparisons`, as one triangular matrix per field (its
    integrators) and per integrator (its fields): A down, B across, each entry ΔPSNR, its
    95 % CI and the verdict's mark (:data:`VERDICT_MARKS`); the views × seeds each entry pairs
    are given once when they are the same for all, else in each entry."""
    found = {}
    for same, value, a_name, b_name, g in V.method_pairs(ok):
        other = "integrator" if same == "field" else "field"
        a, b = V.paired_samples(
            pooled_per_view(g[g[other] == a_name]),
            pooled_per_view(g[g[other] == b_name]),
        )
        if len(a):
            found.setdefault((same, value), {})[(a_name, b_name)] = V.compare(a, b)
    if not found:
        return None
    ns = {c.n for pairs in found.values() for c in pairs.values()}
    one_n = len(ns) == 1
    parts = [
        MARKS_LEGEND
        + (f"; every entry pairs {ns.pop()} views × seeds." if one_n else "; n: views × seeds."),
        "",
    ]

    def entry(c) -> str:
        return f"{c.mean:+.2f} [{c.low:+.2f}, {c.high:+.2f}] " + (
            f"{VERDICT_MARKS.get(c.verdict, '·')}" + ("" if one_n else f" n={c.n}")
        )

    for (same, value), pairs in found.items():
        parts += [f"{same} `{value}`:", "", triangular_table(same, pairs, entry), ""]
    return "\n".join(parts).rstrip()


def triangular_table(same: str, pairs: dict, entry) -> str:
    """One pairs matrix as markdown: A down, B across (``same`` is what the pair shares, so
    the others are integrators for a field and fields for an integrator), ``entry(value)``
    for each pair in ``pairs`` ``{(A, B): value}``, blank where there is none."""
    a_names = sorted({a for a, _ in pairs})
    b_names = sorted({b for _, b in pairs})
    rows = []
    for a in a_names:
        row = {f"A \\ B ({'integrators' if same == 'field' else 'fields'})": a}
        for b in b_names:
            row[b] = "" if (a, b) not in pairs else entry(pairs[(a, b)])
        rows.append(row)
    return pd.DataFrame(rows).to_markdown(index=False, disable_numparse=True)


def paired_comparisons_by_budget(ok: pd.DataFrame) -> str | None:
    """:func:`paired_matrices`, within each colour budget when n_color was swept."""
    if not budget_swept(ok):
        return paired_matrices(ok)
    parts = []
    for n, g in ok.groupby("n_color"):
        t = paired_matrices(g)
        if t:
            parts += [f"n_color={int(n)}:", "", t, ""]
    return "\n".join(parts) or None


def one_seed_note(ok: pd.DataFrame, pairs: bool = True) -> str | None:
    """The caveat of a report whose every configuration ran one seed; ``pairs``: the report
    has paired comparisons of this scene (else it says none could be made)."""
    if ok.empty or int(ok.groupby(config_keys(ok), dropna=False).seed.nunique().max()) > 1:
        return None
    return (
        "Every configuration here ran one seed: its rankings rest on that seed (seed-to-seed "
        "spread is not measured; "
        + (
            "the paired comparisons below cover views only). "
            if pairs
            else "no paired comparison: no two configurations share test views). "
        )
        + "For seed-to-seed spread, rerun with `seed=0,1,2`."
    )


def _cell_name(key: dict) -> str:
    name = f"{key['field']} × {key['integrator']}"
    return name + (f" n_color={int(key['n_color'])}" if "n_color" in key else "")


def takeaway(ok: pd.DataFrame) -> str | None:
    """One scene's takeaway, computed from its records: the best configuration by PSNR (mean
    over seeds), the paired verdict against the runner-up (when both share test views), and
    the configuration that trained fastest."""
    if ok.empty:
        return None
    keys = config_keys(ok)
    g = ok.groupby(keys, dropna=False)
    means = g.psnr.mean().sort_values(ascending=False, kind="stable")
    seeds = g.seed.nunique()
    first = key_row(keys, means.index[0])
    text = f"best PSNR **{_cell_name(first)}** {means.iloc[0]:.2f} dB" + (
        f" (mean of {seeds[means.index[0]]} seeds)" if seeds[means.index[0]] > 1 else ""
    )
    if len(means) > 1:
        second = key_row(keys, means.index[1])
        a = pooled_per_view(g.get_group(means.index[0]))
        b = pooled_per_view(g.get_group(means.index[1]))
        xa, xb = V.paired_samples(a, b)
        text += f"; the runner-up {_cell_name(second)} {means.iloc[1]:.2f} dB"
        if len(xa):
            c = V.compare(xa, xb)
            verdict = (
                "ahead beyond noise"
                if c.verdict == V.BETTER
                else "not separated from it"
                if c.verdict != V.WORSE
                else "behind it on paired views"
            )
            text += (
                f": the best is {verdict} (ΔPSNR {c.mean:+.2f} dB, 95% CI "
                f"[{c.low:+.2f}, {c.high:+.2f}] over {c.n} views × seeds)"
            )
        else:
            text += " (no shared test views: no paired verdict)"
    t = g.train_s.mean().sort_values(kind="stable")
    fast = key_row(keys, t.index[0])
    text += f"; fastest to train: {_cell_name(fast)} {t.iloc[0]:.1f} s ({means[t.index[0]]:.2f} dB)"
    return text + "."


def seed_table(df: pd.DataFrame) -> str | None:
    """The seed study's models: our PSNR (mean over seeds) per scene and integrator beside the
    seed's published PSNR."""
    present = df[df.field.isin(SEED_PUBLISHED) & (df.status == STATUS_OK)]
    if present.empty:
        return None
    rows = []
    for (scene, f, integ), g in present.groupby(["scene", "field", "integrator"]):
        label, pub = SEED_PUBLISHED[f]
        rows.append(
            {
                "scene": scene,
                "model": label,
                "field": f,
                "integrator": integ,
                "seeds": g.seed.nunique(),
                "ours PSNR": g.psnr.mean(),
                "seed published PSNR": pub,
            }
        )
    return md(pd.DataFrame(rows))


# Orderings the seed states beyond its published means: (better, worse, the seed's words).
SEED_EXTRA_CLAIMS = (("ours_grid31", "ours_grid15", "31 grid points over 15"),)


def seed_claims(df: pd.DataFrame) -> str | None:
    """Each ordering the seed's numbers imply between consecutive models (sorted by its
    published PSNR), plus :data:`SEED_EXTRA_CLAIMS`, tested per scene and integrator on our
    records with the paired comparison: holds (our CI says the same), reversed (our CI says the
    opposite) or not resolved (the CI contains 0)."""
    ok = df[df.status == STATUS_OK]
    ranked = sorted(SEED_PUBLISHED, key=lambda f: SEED_PUBLISHED[f][1], reverse=True)
    claims = [
        (
            hi,
            lo,
            f"{SEED_PUBLISHED[hi][0]} {SEED_PUBLISHED[hi][1]:.2f} > "
            f"{SEED_PUBLISHED[lo][0]} {SEED_PUBLISHED[lo][1]:.2f}",
        )
        for hi, lo in zip(ranked[:-1], ranked[1:], strict=True)
    ] + list(SEED_EXTRA_CLAIMS)
    rows = []
    for (scene, integ), g in ok.groupby(["scene", "integrator"]):
        for hi, lo, words in claims:
            a, b = g[g.field == hi], g[g.field == lo]
            if a.empty or b.empty:
                continue
            xa, xb = V.paired_samples(pooled_per_view(a), pooled_per_view(b))
            if not len(xa):
                continue
            c = V.compare(xa, xb)
            verdict = {"better": "holds", "worse": "reversed"}.get(c.verdict, "not resolved")
            rows.append(
                {
                    "scene": scene,
                    "integrator": integ,
                    "the seed's claim": words,
                    "A": hi,
                    "B": lo,
                    **comparison_columns(c),
                    "here": verdict,
                }
            )
    if not rows:
        return None
    return pd.DataFrame(rows).to_markdown(index=False, disable_numparse=True)


def papers_table(fields=None) -> str | None:
    """The papers' published means of ``fields`` (every field with a paper when None); None
    when none of them has one."""
    rows = [
        {"field": f, "paper": p, "PSNR": f"{psnr:.2f}", "SSIM": "" if s is None else f"{s:.3f}"}
        for f, p, psnr, s in PAPERS_PUBLISHED
        if fields is None or f in set(fields)
    ]
    if not rows:
        return None
    # Formatted here: tabulate's number parsing would round SSIM to the PSNR's 2 places.
    return pd.DataFrame(rows).to_markdown(index=False, disable_numparse=True)
