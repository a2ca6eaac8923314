"""Time over target: arrival windows, a coalition's common TOT, speeds, elongation.

Eq. 9-10 and 13 give each member's window ``[L / v_max, L / v_min]``; Eq. 11-12 take a
coalition's TOT as the earliest time in the intersection of its members' windows.
When the windows do not intersect, the members whose paths are too short to arrive that
late even at ``v_min`` are lengthened (:func:`elongated_tot`) instead of the coalition
being dropped.
"""

from __future__ import annotations

import numpy as np


def arrival_windows(lengths_m: np.ndarray, v_min: np.ndarray, v_max: np.ndarray) -> np.ndarray:
    """Per member, the window ``[L / v_max, L / v_min]`` of feasible arrival times (Eq. 9, 10, 13).

    Returns an array of shape ``(..., 2)``.
    """
    lengths_m = np.asarray(lengths_m, dtype=float)
    return np.stack([lengths_m / np.asarray(v_max), lengths_m / np.asarray(v_min)], axis=-1)


def coalition_tot(windows: np.ndarray) -> float | None:
    """Earliest common arrival time of a coalition (Eq. 11-12), or ``None`` if the windows are disjoint."""
    windows = np.asarray(windows, dtype=float).reshape(-1, 2)
    earliest = windows[:, 0].max()
    latest = windows[:, 1].min()
    return float(earliest) if earliest <= latest * (1 + 1e-12) else None


def elongated_tot(
    lengths_m: np.ndarray, v_min: np.ndarray, v_max: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Common TOT with elongation, vectorised over any leading axes.

    ``lengths_m``, ``v_min`` and ``v_max`` have shape ``(..., m)`` for coalitions of m
    members. The TOT is ``T* = max_k L_k / v_max_k``: no member can arrive earlier, and
    every later time needs at least as much elongation. A member that would arrive before
    T* even at ``v_min`` gets ``e_k = T* v_min_k - L_k`` extra metres; when the windows
    intersect (Eq. 12) every ``e_k`` is 0 and T* is the TOT of Eq. 11.

    Returns ``(tot, elongation)`` of shapes ``(...)`` and ``(..., m)``.
    """
    lengths_m = np.asarray(lengths_m, dtype=float)
    tot = (lengths_m / v_max).max(axis=-1)
    elongation = np.maximum(0.0, tot[..., None] * v_min - lengths_m)
    return tot, elongation


def speeds(lengths_m: np.ndarray, tot_s: float | np.ndarray) -> np.ndarray:
    """Each member's constant speed ``v_k = L_k / T*`` that makes it arrive at the TOT."""
    return np.asarray(lengths_m, dtype=float) / tot_s
