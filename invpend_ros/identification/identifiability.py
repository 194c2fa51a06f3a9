"""What the data can tell apart: rank and condition of the Jacobian, the directions they cannot.

The Jacobian J = ∂e/∂p of the innovations (columns scaled to unit norm, so that the units of
the unknowns do not matter) has a singular value near zero for every direction of the
unknowns the data cannot see.  :func:`select` keeps the physical slots in their order of
preference as long as each one adds a direction the data see (relative singular value above
:data:`TOLERANCE`); :func:`directions` names what it dropped — the scale of the equations
(:data:`~invpend_ros.identification.unknowns.SCALE`) by its name, a slot the data do not
depend on at all (the top link's length) as such, any other null direction by its weights.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from invpend_ros.identification.unknowns import SCALE, scale_direction, Slot

#: Relative singular value below which a direction counts as unseen (structural: the
#: central-difference Jacobian resolves about 1e-9 of the largest one).
TOLERANCE = 1e-6


def normalised(J: np.ndarray) -> np.ndarray:
    """Return J with every non-zero column scaled to unit norm.

    Parameters
    ----------
    J : numpy.ndarray
        Jacobian, N × P.

    Returns
    -------
    numpy.ndarray
        The scaled Jacobian (zero columns stay zero).
    """
    norms = np.linalg.norm(J, axis=0)
    return J / np.where(norms > 0, norms, 1.0)


def rank_and_condition(J: np.ndarray) -> tuple[int, int, float]:
    """Return (rank, number of columns, condition number) of the normalised Jacobian.

    Parameters
    ----------
    J : numpy.ndarray
        Jacobian, N × P.

    Returns
    -------
    rank : int
        Singular values above :data:`TOLERANCE` × the largest.
    columns : int
        P.
    condition : float
        σ_max/σ_min (inf when rank-deficient).
    """
    if J.shape[1] == 0:
        return 0, 0, float("nan")
    s = np.linalg.svd(normalised(J), compute_uv=False)
    rank = int(np.sum(s > TOLERANCE * s[0]))
    cond = float(s[0] / s[-1]) if s[-1] > TOLERANCE * s[0] else float("inf")
    return rank, J.shape[1], cond


def _smallest(J: np.ndarray) -> tuple[float, np.ndarray]:
    _, s, Vt = np.linalg.svd(normalised(J), full_matrices=False)
    return float(s[-1] / s[0]), Vt[-1]


def _seen(J: np.ndarray, n_phys: int) -> list[int]:
    """Return the nuisance columns the data depend on."""
    return [j for j in range(n_phys, J.shape[1]) if np.any(J[:, j])]


def select(J: np.ndarray, slots: Sequence[Slot], n_phys: int) -> tuple[list[int], list[int]]:
    """Keep the physical slots, in order, that add a direction the data see.

    Parameters
    ----------
    J : numpy.ndarray
        Jacobian of all candidates (physical columns first, then the nuisance ones).
    slots : Sequence[Slot]
        The physical candidates, in order of preference.
    n_phys : int
        Number of physical columns.

    Returns
    -------
    kept : list of int
        Indices of the slots kept.
    dropped : list of int
        Indices of the slots the data cannot separate from the kept ones.
    """
    nuisance = _seen(J, n_phys)
    kept: list[int] = []
    dropped: list[int] = []
    for i in range(len(slots)):
        ratio, _ = _smallest(J[:, kept + [i] + nuisance])
        (kept if ratio > TOLERANCE and np.any(J[:, i]) else dropped).append(i)
    return kept, dropped


def directions(J: np.ndarray, slots: Sequence[Slot], kept: Sequence[int],
               dropped: Sequence[int], n_phys: int) -> list[dict[str, Any]]:
    """Describe, for each dropped slot, the direction the data cannot see.

    Parameters
    ----------
    J : numpy.ndarray
        Jacobian of all candidates.
    slots : Sequence[Slot]
        The physical candidates.
    kept, dropped : Sequence[int]
        Result of :func:`select`.
    n_phys : int
        Number of physical columns.

    Returns
    -------
    list of dict
        Per dropped slot: ``parameter``, ``kind`` (``scale``, ``no_effect`` or
        ``combination``), ``direction`` (weight per slot label, in relative units) and a
        ``message``.
    """
    nuisance = _seen(J, n_phys)
    out = []
    for i in dropped:
        label = slots[i].label
        if not np.any(J[:, i]):
            out.append({"parameter": label, "kind": "no_effect", "direction": {label: 1.0},
                        "message": f"{label}: the data do not depend on it (it enters no "
                                   f"equation of motion); fixed at its belief "
                                   f"{slots[i].belief:g}"})
            continue
        cols = list(kept) + [i]
        _, v = _smallest(J[:, cols + nuisance])
        norms = np.linalg.norm(J[:, cols], axis=0)
        w = v[:len(cols)] / np.where(norms > 0, norms, 1.0)     # back to the unknowns p
        w = w / np.abs(w).max()
        sub = [slots[c] for c in cols]
        weights = {s.label: round(float(x), 4) for s, x in zip(sub, w) if abs(x) > 1e-3}
        along = abs(float(scale_direction(sub) @ (w / np.linalg.norm(w))))
        if along > 0.99:
            names = sorted({s.name for s in slots if s.name in SCALE},
                           key=SCALE.index)
            msg = (f"scaling every mass and inertia, the friction coefficients and "
                   f"actuator_gain ({', '.join(SCALE)}) by one factor leaves the equations "
                   f"unchanged: commanded force and motion alone cannot separate "
                   f"{', '.join(names)} (no known push in the recording); fix one of them — "
                   f"{label} is fixed at its belief {slots[i].belief:g} (or record a known "
                   f"push on applied_disturbance)")
            out.append({"parameter": label, "kind": "scale", "direction": weights,
                        "message": msg})
        else:
            terms = " + ".join(f"{x:g}·{k}" for k, x in weights.items())
            out.append({"parameter": label, "kind": "combination", "direction": weights,
                        "message": f"{label}: the data cannot separate it from the others "
                                   f"(null direction {terms}, in relative units); fixed at "
                                   f"its belief {slots[i].belief:g}"})
    return out
