"""Outputs of a campaign: the human summary, ``campaign.json``, ``cases.csv``, ``success.png``."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from invpend_ros.analysis.run_metrics import json_ready


def varied_columns(cases: Sequence[Mapping[str, Any]]) -> list[tuple[str, str, int | None]]:
    """(column, parameter, element) of every varied value; vectors get ``name[i]`` columns."""
    if not cases:
        return []
    cols = []
    for name, value in cases[0]["plant"].items():
        if isinstance(value, list):
            cols += [(f"{name}[{i}]", name, i) for i in range(len(value))]
        else:
            cols.append((name, name, None))
    return cols


def _value(case: Mapping[str, Any], name: str, i: int | None) -> Any:
    v = case["plant"][name]
    return v if i is None else v[i]


def write_csv(path: Path, cases: Sequence[Mapping[str, Any]]) -> Path:
    """One row per case: the varied values, then ``stabilised`` and ``fell``."""
    cols = varied_columns(cases)
    with path.open("w", newline="") as fh:
        out = csv.writer(fh)
        out.writerow([c for c, _, _ in cols] + ["stabilised", "fell"])
        for case in cases:
            out.writerow([repr(_value(case, n, i)) for _, n, i in cols]
                         + [int(case["stabilised"]), int(case["fell"])])
    return path


def plot_success(path: Path, cases: Sequence[Mapping[str, Any]], bins: int = 10) -> Path:
    """Share stabilised over each varied value (binned), one panel per value."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    cols = [c for c in varied_columns(cases) if c[1] != "seed"]
    fig, axes = plt.subplots(max(1, len(cols)), 1, figsize=(6, 2.6 * max(1, len(cols))),
                             squeeze=False)
    ok = np.array([c["stabilised"] for c in cases], dtype=float)
    for ax, (col, name, i) in zip(axes[:, 0], cols):
        v = np.array([_value(c, name, i) for c in cases], dtype=float)
        edges = np.linspace(v.min(), v.max(), bins + 1) if v.max() > v.min() else \
            np.array([v.min() - 0.5, v.min() + 0.5])
        which = np.clip(np.digitize(v, edges) - 1, 0, len(edges) - 2)
        count = np.bincount(which, minlength=len(edges) - 1)
        rate = np.bincount(which, weights=ok, minlength=len(edges) - 1) / np.maximum(count, 1)
        centre = 0.5 * (edges[1:] + edges[:-1])
        ax.bar(centre[count > 0], rate[count > 0], width=np.diff(edges)[0] * 0.9,
               color="tab:blue", alpha=0.7)
        ax.plot(v, ok * 1.04 - 0.02, "|", color="k", alpha=0.3)
        ax.set_xlabel(col)
        ax.set_ylabel("stabilised share")
        ax.set_ylim(-0.05, 1.05)
    if not cols:
        axes[0, 0].text(0.5, 0.5, f"nothing varied but the seed: {ok.mean():.1%} stabilised",
                        ha="center", va="center")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def write_outputs(out: Path, doc: Mapping[str, Any]) -> dict[str, str]:
    """Write ``campaign.json``, ``cases.csv`` and ``success.png`` into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "campaign.json").write_text(json.dumps(json_ready(doc), indent=2) + "\n")
    write_csv(out / "cases.csv", doc["cases"])
    plot_success(out / "success.png", doc["cases"])
    return {k: str(out / k) for k in ("campaign.json", "cases.csv", "success.png")}


def format_report(doc: Mapping[str, Any], out: Path | None) -> str:
    """Human-readable summary (what the CLI prints without ``--json``)."""
    lo, hi = doc["ci95"]
    fell = sum(c["fell"] for c in doc["cases"])
    rate = doc["trajectories_per_s"]
    lines = [
        f"campaign: {doc['samples']} samples, stabilised {doc['success_rate']:.1%} "
        f"(95 % CI {lo:.1%} – {hi:.1%}), fell {fell}",
        f"engine: Dask {doc['scheduler']}, {doc['workers']} workers, "
        + (f"{rate:.1f} trajectories/s" if rate else "n/a"),
    ]
    nc = doc["nodes_check"]
    if nc["replayed"]:
        lines.append(f"nodes check: {nc['agree']}/{nc['replayed']} verdicts agree with the real "
                     "nodes (lockstep)")
    if out is not None:
        lines.append(f"written: {out}/campaign.json, cases.csv, success.png")
    return "\n".join(lines)
