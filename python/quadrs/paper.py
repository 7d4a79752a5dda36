"""The paper as printed: its errata E1–E7 and its matrices with the typos kept.

Source: Z. Tahir, W. Tahir, S. A. Liaqat, "State Space System Modelling of a Quad Copter UAV".
The corrected model (:func:`quadrs.model_6dof`) follows the project's conventions; this module
lets a user see, and a test check, exactly where the printed text differs from it.
"""

from __future__ import annotations

import dataclasses
from typing import Tuple

import numpy as np

from ._validate import choice
from .params import QuadParams

__all__ = ["Erratum", "errata", "printed_matrices"]


@dataclasses.dataclass(frozen=True)
class Erratum:
    """One place where the paper's printed text disagrees with its own equations.

    ``entries`` lists the (matrix, row, column) positions, 0-based, in which the printed matrices
    of :func:`printed_matrices` differ from the corrected model because of this erratum.
    """

    id: str
    where: str
    printed: str
    correct: str
    why: str
    entries: Tuple[Tuple[str, int, int], ...] = ()


_ERRATA = (
    Erratum("E1", "eq. 10", "x'' = -T cos θ / m", "x'' = -T sin θ / m",
            "with sin θ ≈ θ (eq. 11) and T ≈ m g (eq. 12) this gives eq. 13; cos θ does not"),
    Erratum("E2", "eq. 9 vs 6DOF equations", "z'' = (T - m g)/m, z called \"height\"", "z'' = -U1/m, z down",
            "the x and y signs (eq. 13, 14) hold only with z down; the paper's own 6DOF state equation says "
            "z'' = -U1/m"),
    Erratum("E3", "B in eq. 26 and the extracted B", "+1/m", "-1/m",
            "the 6DOF state equation z'' = -U1/m", (("B", 5, 0),)),
    Erratum("E4", "extracted B after eq. 26", "1/m in row 5 (y'')", "row 6 (z'')",
            "eq. 26 itself has it in row 6; U1 is vertical force", (("B", 4, 0),)),
    Erratum("E5", "extracted A after eq. 26",
            "rows 7-9 have their 1 one column left (row 7 → ψ, row 8 → φ', row 9 → θ')",
            "row 7 → φ', row 8 → θ', row 9 → ψ' (columns 10, 11, 12, 1-based)",
            "eq. 26 itself is right: φ' is the derivative of φ",
            (("A", 6, 8), ("A", 6, 9), ("A", 7, 9), ("A", 7, 10), ("A", 8, 10), ("A", 8, 11))),
    Erratum("E6", "input list (24)", "U2 \"pitch torque (about x)\", U3 \"roll torque (about y)\"",
            "U2 roll torque about x, U3 pitch torque about y", "φ'' = U2/Ix, θ'' = U3/Iy"),
    Erratum("E7", "text of 3.1.2", "\"rotor 1 produces positive torque about x-axis\"", "about the y-axis",
            "the section is about pitch"),
)


def errata() -> Tuple[Erratum, ...]:
    """The errata E1–E7 as records (id, where, printed, correct, why, entries)."""
    return _ERRATA


def printed_matrices(dof: str, p: QuadParams, source: str = "extracted") -> Tuple[np.ndarray, ...]:
    """(A, B, C, D) exactly as the paper prints them, typos kept.

    Parameters
    ----------
    dof : {"3dof", "6dof"}
        "3dof": eq. 21–22 (the paper's "+" layout; they carry no erratum). "6dof": eq. 26–27.
    p : QuadParams
        Values for m, d, Ix, Iy, Iz, c, g.
    source : {"extracted", "eq26"}
        6DOF only. "extracted": the matrices printed after eq. 26 (errata E3, E4, E5);
        "eq26": the matrix equation 26 itself (erratum E3 only).
    """
    dof = choice("dof", dof, ("3dof", "6dof"))
    source = choice("source", source, ("extracted", "eq26"))
    if not isinstance(p, QuadParams):
        raise TypeError(f"p: must be a QuadParams, got {type(p).__name__}")
    m, d, c, g = p.mass, p.arm, p.yaw_coeff, p.g
    Ix, Iy, Iz = p.inertia
    if dof == "3dof":
        A = np.zeros((6, 6))
        A[0, 3] = A[1, 4] = A[2, 5] = 1.0
        B = np.zeros((6, 4))
        B[3] = [0, d / Ix, 0, -d / Ix]
        B[4] = [d / Iy, 0, -d / Iy, 0]
        B[5] = [-c / Iz, c / Iz, -c / Iz, c / Iz]
        C = np.hstack([np.eye(3), np.zeros((3, 3))])
        return A, B, C, np.zeros((3, 4))
    A = np.zeros((12, 12))
    A[0, 3] = A[1, 4] = A[2, 5] = 1.0
    A[3, 7] = -g
    A[4, 6] = g
    if source == "extracted":
        A[6, 8] = A[7, 9] = A[8, 10] = 1.0  # E5: one column left
    else:
        A[6, 9] = A[7, 10] = A[8, 11] = 1.0
    B = np.zeros((12, 4))
    B[4 if source == "extracted" else 5, 0] = 1.0 / m  # E3 (sign) and, extracted, E4 (row)
    B[9, 1] = 1.0 / Ix
    B[10, 2] = 1.0 / Iy
    B[11, 3] = 1.0 / Iz
    C = np.zeros((6, 12))
    for row, col in enumerate((0, 1, 2, 6, 7, 8)):
        C[row, col] = 1.0
    return A, B, C, np.zeros((6, 4))
