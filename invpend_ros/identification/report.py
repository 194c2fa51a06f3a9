"""The fit report PNG: measured vs predicted outputs, residuals, their autocorrelation, the table.

Rows per measured channel: the measurement, the one-step prediction C x̂⁻_k and the
multi-step prediction (the model simulated open loop for :data:`HORIZON` s from the
filtered state at the start of each window); the weighted innovations; their
autocorrelation with the ±1.96/√N bounds.  A last panel holds the parameter table.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import numpy as np

from invpend_ros.identification.unknowns import apply, model_of
from invpend_ros.identification.predictor import simulate
from invpend_ros.identification.whiteness import autocorrelation

#: Horizon of the multi-step prediction, s.
HORIZON = 1.0


def _table(result: Mapping[str, Any]) -> list[list[str]]:
    rows = []
    for name, v in result["estimates"].items():
        sds = result["std_errors"][name]
        vs, ss = (v, sds) if isinstance(v, list) else ([v], [sds])
        for i, (x, sd) in enumerate(zip(vs, ss)):
            label = f"{name}[{i}]" if isinstance(v, list) else name
            rows.append([label, f"{x:.5g}", "fixed" if sd is None else f"{sd:.2g}"])
    return rows


def write(identified: Any, path: str | Path) -> Path:
    """Draw the report of an :class:`~invpend_ros.identification.procedure.Identified`.

    Parameters
    ----------
    identified : Identified
        Problem, fit and result of :func:`~invpend_ros.identification.procedure.identify`.
    path : str or Path
        The PNG to write.

    Returns
    -------
    Path
        The file written.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    prob, fit, result = identified.problem, identified.fit, identified.result
    rec = prob.rec
    _, priors = prob.residuals(fit.p[None, :], keep=True)
    x_prior = priors[:, 0, :]
    batch = prob.batch(fit.p[None, :])
    K = batch.K[0]
    v = apply(prob.values, prob.slots, fit.theta)
    model = model_of(prob.model, v)
    t = np.arange(rec.n) * rec.period
    steps = max(1, int(round(HORIZON / rec.period)))
    multi = np.full_like(x_prior, np.nan)
    for start in range(0, rec.n, steps):
        y = rec.y[start]
        x0 = x_prior[start] + (K @ (y - x_prior[start, prob.state_index])
                               if np.all(np.isfinite(y)) else 0.0)
        part = simulate(model, v["actuator_gain"], v["actuation_delay"], rec, x0, start, steps)
        multi[start:start + len(part)] = part
    m = len(rec.channels)
    fig, axes = plt.subplots(m + 1, 3, figsize=(15, 3.0 * (m + 1)), squeeze=False)
    valid = np.all(np.isfinite(rec.y), axis=1)
    bound = result["whiteness"]["bound"]
    for j, ch in enumerate(rec.channels):
        i = prob.state_index[j]
        ax = axes[j][0]
        ax.plot(t, rec.y[:, j], "k.", ms=1.5, label="measured")
        ax.plot(t, x_prior[:, i], "b-", lw=0.8, label="one-step")
        ax.plot(t, multi[:, i], "r-", lw=0.8, label=f"{HORIZON:g} s ahead")
        ax.set_ylabel(ch)
        ax.legend(fontsize=7, loc="upper right")
        axes[j][1].plot(t[valid], fit.residuals[:, j], "k-", lw=0.5)
        axes[j][1].set_ylabel("innovation / σ")
        r = autocorrelation(fit.residuals[:, j])
        axes[j][2].stem(np.arange(len(r)), r, basefmt=" ")
        axes[j][2].axhline(bound, color="r", ls="--")
        axes[j][2].axhline(-bound, color="r", ls="--")
        p = result["whiteness"]["channels"][ch]["p_value"]
        axes[j][2].set_title(f"autocorrelation, Ljung–Box p = {p:.3g}", fontsize=9)
    for ax in axes[m]:
        ax.axis("off")
    axes[m][0].set_xlabel("t (s)")
    tab = axes[m][1].table(cellText=_table(result), colLabels=["parameter", "estimate", "σ"],
                           loc="center")
    tab.scale(1.0, 1.2)
    axes[m][2].text(0.0, 0.9, "\n".join(u["message"][:90] for u in result["unidentifiable"])
                    or "every requested parameter identified", fontsize=7, va="top",
                    wrap=True)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
