"""PNG plots of a campaign's rows (matplotlib Agg): pass rate and each metric against
each varied key, and heat maps of them when exactly two grid keys are varied."""

from __future__ import annotations

import math
from pathlib import Path

from .grid import Campaign
from .rows import columns
from .spec import fmt
from .task import METRICS


def _num(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        return math.nan


def metric_columns(c: Campaign) -> list[str]:
    cols = columns(c)
    return list(METRICS) + [k for k in cols if k.endswith(".value")]


def _mean(values: list[float]) -> float:
    finite = [v for v in values if math.isfinite(v)]
    return sum(finite) / len(finite) if finite else math.nan


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name)


def write_plots(c: Campaign, rows: list[dict[str, str]], folder: Path) -> list[Path]:
    """Write the plots into `folder`; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not rows:
        return []
    out: list[Path] = []
    metrics = [m for m in metric_columns(c) if any(math.isfinite(_num(r.get(m, ""))) for r in rows)]
    for axis in c.grid_axes + c.drawn_axes:
        key = axis.key
        order = [fmt(v) for v in axis.values] if axis.values else None
        xs_of = (lambda r, order=order, key=key: order.index(r[key])) if order else (lambda r, key=key: _num(r[key]))
        fig, ax = plt.subplots(figsize=(6, 4))
        if order:
            rates = []
            for v in order:
                sel = [r for r in rows if r[key] == v]
                rates.append(sum(r["passed"] == "1" for r in sel) / len(sel) if sel else math.nan)
            ax.plot(range(len(order)), rates, "o-")
            ax.set_xticks(range(len(order)), order, rotation=45 if len(order) > 8 else 0)
        else:  # per-flight draws: pass (1) / fail (0) per flight
            ax.scatter([_num(r[key]) for r in rows], [r["passed"] == "1" for r in rows], alpha=0.5)
        ax.set_xlabel(key)
        ax.set_ylabel("pass rate")
        ax.set_ylim(-0.05, 1.05)
        ax.set_title(f"{c.file.stem}: pass rate vs {key}")
        out.append(_save(fig, folder / f"pass_rate_vs_{_safe(key)}.png"))
        if metrics:
            ncol = min(3, len(metrics))
            nrow = math.ceil(len(metrics) / ncol)
            fig, axes = plt.subplots(nrow, ncol, figsize=(4.5 * ncol, 3.2 * nrow), squeeze=False)
            for m, ax in zip(metrics, axes.flat):
                ok = [r for r in rows if r["passed"] == "1"]
                bad = [r for r in rows if r["passed"] != "1"]
                for sel, colour, label in ((ok, "tab:green", "pass"), (bad, "tab:red", "fail")):
                    ax.scatter(
                        [xs_of(r) for r in sel],
                        [_num(r.get(m, "")) for r in sel],
                        s=12,
                        c=colour,
                        alpha=0.6,
                        label=label,
                    )
                if order:
                    means = [_mean([_num(r.get(m, "")) for r in rows if r[key] == v]) for v in order]
                    ax.plot(range(len(order)), means, "k-", lw=1, label="mean")
                    ax.set_xticks(range(len(order)), order, rotation=45 if len(order) > 8 else 0, fontsize=7)
                ax.set_title(m, fontsize=8)
                ax.set_xlabel(key, fontsize=7)
            for ax in list(axes.flat)[len(metrics) :]:
                ax.axis("off")
            axes.flat[0].legend(fontsize=7)
            fig.tight_layout()
            out.append(_save(fig, folder / f"metrics_vs_{_safe(key)}.png"))
    if len(c.grid_axes) == 2:
        out += _heatmaps(c, rows, folder, metrics, plt)
    return out


def _heatmaps(c: Campaign, rows, folder: Path, metrics: list[str], plt) -> list[Path]:
    import numpy as np

    a, b = c.grid_axes
    va, vb = [fmt(v) for v in a.values], [fmt(v) for v in b.values]
    out = []
    for name in ["passed", *metrics]:
        grid = np.full((len(vb), len(va)), np.nan)
        for i, x in enumerate(va):
            for j, y in enumerate(vb):
                grid[j, i] = _mean([_num(r.get(name, "")) for r in rows if r[a.key] == x and r[b.key] == y])
        fig, ax = plt.subplots(figsize=(max(5.0, 2.0 + 0.7 * len(va)), max(3.5, 1.5 + 0.5 * len(vb))))
        im = ax.imshow(grid, origin="lower", aspect="auto", cmap="RdYlGn" if name == "passed" else "viridis")
        if grid.size <= 200:
            for (j, i), v in np.ndenumerate(grid):
                if math.isfinite(v):
                    ax.text(i, j, f"{v:.3g}", ha="center", va="center", fontsize=7)
        ax.set_xticks(range(len(va)), va, rotation=45 if len(va) > 6 else 0)
        ax.set_yticks(range(len(vb)), vb)
        ax.set_xlabel(a.key)
        ax.set_ylabel(b.key)
        ax.set_title("pass rate" if name == "passed" else f"mean {name}", fontsize=9)
        fig.colorbar(im, ax=ax)
        fig.tight_layout()
        out.append(_save(fig, folder / f"heatmap_{'pass_rate' if name == 'passed' else _safe(name)}.png"))
    return out


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
