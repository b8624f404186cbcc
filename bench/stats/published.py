"""Published numbers beside ours: per-scene tables and the rank agreement with the papers.

The papers' figures live in ``configs/published/<field>.yaml`` (one file per field family, with
the paper, its table, protocol and budget, and per-scene PSNR / SSIM on NeRF-synthetic) and the
seed study's in ``configs/published/seed.yaml``; this module reads them and writes the report
section "ours beside the papers, per scene": for each NeRF-synthetic scene in the records, every
field's PSNR / SSIM and rank here and in its paper, and Kendall's τ between the two field
rankings (``scipy.stats.kendalltau``, τ-b), per scene and integrator, with its mean over scenes.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd
import yaml
from scipy.stats import kendalltau

from nvsbench.configs import CONFIG_DIR

PUBLISHED_DIR = Path(CONFIG_DIR) / "published"
SEED_FILE = "seed.yaml"
# Keys every paper file must carry (the report cites each number by paper and table).
PAPER_KEYS = ("field", "label", "paper", "table", "protocol", "budget", "source", "mean", "scenes")
# The papers' common protocol and scale, named in the report's one-line comparison.
PAPERS_RESOLUTION = 800
PAPERS_TEST_VIEWS = 200
# Order of the fields in tables (publication order); fields of other files follow, sorted.
FIELD_ORDER = ("nerf", "nerf_sh", "nsvf", "dvgo", "plenoxels", "ngp", "gaussians")
# Fewer fields than this on a scene give no ranking to compare.
MIN_FIELDS_FOR_TAU = 2


class PublishedError(ValueError):
    """A file under configs/published/ is missing a key or malformed."""


def _read_yaml(path: Path) -> dict:
    with open(path) as f:
        doc = yaml.safe_load(f)
    if not isinstance(doc, dict):
        raise PublishedError(f"{path}: top level must be a mapping")
    return doc


def load_papers(root: Path = PUBLISHED_DIR) -> dict[str, dict]:
    """Every paper file under ``root`` keyed by our field name (the seed study excluded)."""
    papers = {}
    for path in sorted(Path(root).glob("*.yaml")):
        if path.name == SEED_FILE:
            continue
        doc = _read_yaml(path)
        missing = [k for k in PAPER_KEYS if k not in doc]
        if missing:
            raise PublishedError(f"{path}: missing key(s) {', '.join(missing)}")
        for scene, m in doc["scenes"].items():
            if not isinstance(m, Mapping) or not isinstance(m.get("psnr"), int | float):
                raise PublishedError(f"{path}: scenes.{scene} needs a numeric 'psnr'")
        papers[str(doc["field"])] = doc
    rank = {f: i for i, f in enumerate(FIELD_ORDER)}
    return dict(sorted(papers.items(), key=lambda kv: (rank.get(kv[0], len(rank)), kv[0])))


def load_seed(root: Path = PUBLISHED_DIR) -> dict:
    return _read_yaml(Path(root) / SEED_FILE)


def seed_published(root: Path = PUBLISHED_DIR) -> dict[str, tuple[str, float]]:
    """``{field: (the seed's label, its mean PSNR)}`` for the report's seed-study table."""
    return {f: (m["label"], float(m["psnr"])) for f, m in load_seed(root)["models"].items()}


def papers_published(root: Path = PUBLISHED_DIR) -> list[tuple[str, str, float, float | None]]:
    """``[(field, paper label, mean PSNR, mean SSIM or None)]`` as each paper states its mean."""
    return [
        (f, p["label"], float(p["mean"]["psnr"]), p["mean"].get("ssim"))
        for f, p in load_papers(root).items()
    ]


def per_scene(papers: Mapping[str, dict]) -> pd.DataFrame:
    """One row per (field, scene): ``field, scene, psnr, ssim`` from the papers."""
    rows = [
        {"field": f, "scene": s, "psnr": float(m["psnr"]), "ssim": m.get("ssim")}
        for f, p in papers.items()
        for s, m in p["scenes"].items()
    ]
    return pd.DataFrame(rows, columns=["field", "scene", "psnr", "ssim"])


def kendall_tau(ours: Mapping[str, float], theirs: Mapping[str, float]) -> tuple[float, int]:
    """Kendall's τ-b between two scores of the same fields, and how many fields both have.

    ``ours`` and ``theirs`` map field -> PSNR; only fields in both count. τ = 1: the same
    order; −1: reversed; nan when fewer than two fields are shared (or one side is constant).
    """
    common = sorted(set(ours) & set(theirs))
    if len(common) < MIN_FIELDS_FOR_TAU:
        return float("nan"), len(common)
    tau = kendalltau([ours[f] for f in common], [theirs[f] for f in common]).statistic
    return float(tau), len(common)


def discordant_pairs(ours: Mapping[str, float], theirs: Mapping[str, float]) -> list[str]:
    """Field pairs ordered one way here and the other way in the papers, as ``a > b here``."""
    out = []
    for a, b in itertools.combinations(sorted(set(ours) & set(theirs)), 2):
        here, there = np.sign(ours[a] - ours[b]), np.sign(theirs[a] - theirs[b])
        if here * there < 0:
            hi, lo = (a, b) if here > 0 else (b, a)
            out.append(f"{hi} > {lo}")
    return out


def _ours(ok: pd.DataFrame) -> pd.DataFrame:
    """Mean over seeds (and colour budgets) of each scene × integrator × field."""
    return ok.groupby(["scene", "integrator", "field"], as_index=False)[["psnr", "ssim"]].mean()


def rank_agreement(ok: pd.DataFrame, papers: Mapping[str, dict]) -> pd.DataFrame:
    """Kendall's τ of our field ranking against the papers', per scene and integrator.

    ``ok``: successful cells (columns scene, integrator, field, psnr). Rows: scene, integrator,
    fields (how many are compared), tau, disagreements (the discordant pairs).
    """
    pub = per_scene(papers)
    rows = []
    for (scene, integ), g in _ours(ok).groupby(["scene", "integrator"]):
        theirs = dict(pub[pub.scene == scene][["field", "psnr"]].values)
        ours = dict(g[["field", "psnr"]].values)
        tau, n = kendall_tau(ours, theirs)
        rows.append(
            {
                "scene": scene,
                "integrator": integ,
                "fields": n,
                "tau": tau,
                "disagreements": ", ".join(discordant_pairs(ours, theirs)) or "none",
            }
        )
    return pd.DataFrame(rows, columns=["scene", "integrator", "fields", "tau", "disagreements"])


def mean_tau(agree: pd.DataFrame) -> dict[str, tuple[float, int]]:
    """``{integrator: (mean τ over the scenes that have one, how many scenes)}``."""
    out = {}
    for integ, g in agree.groupby("integrator"):
        taus = g.tau.dropna()
        out[str(integ)] = (float(taus.mean()) if len(taus) else float("nan"), len(taus))
    return out


def mean_tau_line(agree: pd.DataFrame) -> str:
    parts = []
    for integ, (tau, n) in mean_tau(agree).items():
        if n == 0:
            parts.append(f"{integ} n/a (no scene with {MIN_FIELDS_FOR_TAU} fields both rank)")
        else:
            parts.append(f"{integ} {tau:.2f} ({n} scene{'s' if n != 1 else ''})")
    return "; ".join(parts)


def scene_comparison(ok_scene: pd.DataFrame, papers: Mapping[str, dict], scene: str) -> str:
    """Markdown: each field's paper PSNR / SSIM / rank beside ours (per integrator) on a scene."""
    pub = per_scene(papers)
    pub = pub[pub.scene == scene].set_index("field")
    ours = _ours(ok_scene)
    fields = sorted(set(pub.index) | set(ours.field))
    t = pd.DataFrame({"field": fields})
    t["paper PSNR"] = [pub.psnr.get(f, np.nan) for f in fields]
    t["paper SSIM"] = [pub.ssim.get(f, np.nan) for f in fields]
    t["paper rank"] = t["paper PSNR"].rank(ascending=False, method="min")
    fmt = ["", ".2f", ".3f", ".0f"]
    for integ, g in ours.groupby("integrator"):
        by = g.set_index("field")
        psnr = pd.Series([by.psnr.get(f, np.nan) for f in fields])
        # Our rank among the fields the papers also rank, so the two rank columns compare.
        shared = psnr.where(t["paper PSNR"].notna())
        t[f"ours PSNR ({integ})"] = psnr
        t[f"ours SSIM ({integ})"] = [by.ssim.get(f, np.nan) for f in fields]
        t[f"ours rank ({integ})"] = shared.rank(ascending=False, method="min")
        fmt += [".2f", ".3f", ".0f"]
    t = t.sort_values(["paper rank", "field"], na_position="last")
    return t.to_markdown(index=False, floatfmt=tuple(fmt)).replace(" nan ", "  –  ")


def _scale_line(records: list[dict], scenes: set[str]) -> str:
    """One line naming how our cells differ from the papers' (resolution, budget, protocol)."""
    mine = [r for r in records if r.get("status") == "ok" and r.get("scene") in scenes]
    res = sorted({"×".join(map(str, (r.get("dataset") or {}).get("resolution", []))) for r in mine})
    views = sorted({str((r.get("dataset") or {}).get("n_test", "?")) for r in mine})
    budgets = sorted({str(r.get("budget")) for r in mine})
    devices = sorted({str((r.get("machine") or {}).get("device", "?")) for r in mine})
    downs = sorted(
        {str(((r.get("config") or {}).get("scene") or {}).get("downscale")) for r in mine}
    )
    return (
        f"Ours: {', '.join(res)} px (downscaled ×{', '.join(downs)}), budget "
        f"{', '.join(budgets)} on {', '.join(devices)}, {', '.join(views)} test views; theirs: "
        f"{PAPERS_RESOLUTION}×{PAPERS_RESOLUTION}, all {PAPERS_TEST_VIEWS} test views, GPU "
        "training of minutes to days (each paper's budget below). Compare orderings, not values."
    )


def published_section(
    df: pd.DataFrame, records: list[dict], root: Path = PUBLISHED_DIR
) -> list[str]:
    """Report lines: ours beside the papers on each NeRF-synthetic scene, then Kendall's τ.

    ``df``: the report's frame (one row per cell); ``records``: the records it came from. Empty
    when no successful cell ran on a scene the papers report.
    """
    papers = load_papers(root)
    known = set(per_scene(papers).scene)
    ok = df[(df.status == "ok") & df.scene.isin(known)] if not df.empty else df
    if ok.empty:
        return []
    scenes = sorted(set(ok.scene))
    lines = [
        "## Ours beside the papers, per scene (NeRF-synthetic)",
        "",
        _scale_line(records, set(scenes)),
        "",
        "Ranks order the fields the papers report (1 = highest PSNR); our rank is among those "
        "same fields.",
        "",
    ]
    for scene in scenes:
        lines += [f"### `{scene}`", "", scene_comparison(ok[ok.scene == scene], papers, scene), ""]
    agree = rank_agreement(ok, papers)
    lines += [
        "### Rank agreement with the papers (Kendall's τ)",
        "",
        "τ between our field ranking by PSNR and the papers' on the same scene (scipy "
        "`kendalltau`, τ-b over the fields both rank): 1 = the same order, 0 = unrelated, "
        "−1 = reversed. Disagreements are the pairs ordered the other way here.",
        "",
        agree.to_markdown(index=False, floatfmt=("", "", ".0f", ".2f", "")),
        "",
    ]
    lines += ["Mean τ over scenes: " + mean_tau_line(agree), ""]
    lines += [
        "Sources of the published numbers (`configs/published/`):",
        "",
    ]
    for f, p in papers.items():
        lines.append(f"- `{f}`: {p['paper']}; {p['table']}. {p['budget']}. {p['source']}.")
    lines.append("")
    return lines
