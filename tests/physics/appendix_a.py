"""The seed report's Appendix A inertia matrix A(q), transcribed by hand, entry by entry.

Written from the report's text (``shared/seed/000_3ec77dd2733ecd09.txt``, Appendix A), term
for term in the report's order, so that a reader can hold the two side by side. This is the
test oracle for :func:`biped_env.physics.dynamics.inertia_matrix`; it shares no code with the model.

Where the extracted text is damaged the reading is stated next to the entry:

- A23 is cut off after its fifth term (``+ m2 r2 sin(alpha - betaL + gammaL)``); its last
  term is taken from the symmetric entry A32, which has it.
- A33's second line reads ``(2 l1 m2 r0)^2 + 2 m1 r0 r1) cos(betaL)``, a broken
  ``(2 l1 m2 r0 + 2 m1 r0 r1) cos(betaL)``: read by the same entry's betaR term, which is
  intact (A33 is on the diagonal and has no symmetric partner). Its last line's
  ``cos(betaR (-gammaR)`` is read as ``cos(betaR - gammaR)``, like the betaL term.
- A35 and A53 have ``beta_B``, ``gamma_B`` and ``m_varrho`` for ``beta_R``, ``gamma_R`` and
  ``m_2`` (letters misread); both entries are read with R and m2 (the two agree then, and
  they agree with A34/A43 with L replaced by R).
"""

from __future__ import annotations

from math import cos, sin

import numpy as np


def appendix_a(q: np.ndarray, l: np.ndarray, r: np.ndarray, m: np.ndarray) -> np.ndarray:
    """A(q) (7 x 7) of report Appendix A for q = [x0, y0, alpha, betaL, betaR, gammaL, gammaR]."""
    _, _, a, bL, bR, cL, cR = (float(v) for v in q)
    _, l1, _ = (float(v) for v in l)
    r0, r1, r2 = (float(v) for v in r)
    m0, m1, m2 = (float(v) for v in m)
    A = np.full((7, 7), np.nan)

    A[0, 0] = m0 + 2 * m1 + 2 * m2
    A[0, 1] = 0.0
    A[0, 2] = ((-2 * m1 * r0 - 2 * m2 * r0) * cos(a) + (-l1 * m2 - m1 * r1) * cos(a - bL)
               - l1 * m2 * cos(a - bR)
               - m1 * r1 * cos(a - bR) - m2 * r2 * cos(a - bL + cL) - m2 * r2 * cos(a - bR + cR))
    A[0, 3] = (l1 * m2 + m1 * r1) * cos(a - bL) + m2 * r2 * cos(a - bL + cL)
    A[0, 4] = (l1 * m2 + m1 * r1) * cos(a - bR) + m2 * r2 * cos(a - bR + cR)
    A[0, 5] = -m2 * r2 * cos(a - bL + cL)
    A[0, 6] = -m2 * r2 * cos(a - bR + cR)

    A[1, 0] = 0.0
    A[1, 1] = m0 + 2 * m1 + 2 * m2
    A[1, 2] = ((2 * m1 * r0 + 2 * m2 * r0) * sin(a) + (l1 * m2 + m1 * r1) * sin(a - bL)
               + l1 * m2 * sin(a - bR)
               + m1 * r1 * sin(a - bR) + m2 * r2 * sin(a - bL + cL)
               # damaged: the report's A23 stops here; last term from A32
               + m2 * r2 * sin(a - bR + cR))
    A[1, 3] = (-l1 * m2 - m1 * r1) * sin(a - bL) - m2 * r2 * sin(a - bL + cL)
    A[1, 4] = (-l1 * m2 - m1 * r1) * sin(a - bR) - m2 * r2 * sin(a - bR + cR)
    A[1, 5] = m2 * r2 * sin(a - bL + cL)
    A[1, 6] = m2 * r2 * sin(a - bR + cR)

    A[2, 0] = ((-2 * m1 * r0 - 2 * m2 * r0) * cos(a) + (-l1 * m2 - m1 * r1) * cos(a - bL)
               - l1 * m2 * cos(a - bR)
               - m1 * r1 * cos(a - bR) - m2 * r2 * cos(a - bL + cL) - m2 * r2 * cos(a - bR + cR))
    A[2, 1] = ((2 * m1 * r0 + 2 * m2 * r0) * sin(a) + (l1 * m2 + m1 * r1) * sin(a - bL)
               + l1 * m2 * sin(a - bR)
               + m1 * r1 * sin(a - bR) + m2 * r2 * sin(a - bL + cL) + m2 * r2 * sin(a - bR + cR))
    A[2, 2] = (2 * l1**2 * m2 + 2 * m1 * r0**2 + 2 * m2 * r0**2 + 2 * m1 * r1**2
               + 2 * m2 * r2**2
               # damaged in the report: "(2 l1 m2 r0)^2 + 2 m1 r0 r1) cos(betaL)"
               + (2 * l1 * m2 * r0 + 2 * m1 * r0 * r1) * cos(bL)
               + (2 * l1 * m2 * r0 + 2 * m1 * r0 * r1) * cos(bR)
               + 2 * m2 * r0 * r2 * cos(bL - cL) + 2 * l1 * m2 * r2 * cos(cL)
               # damaged in the report: "cos(betaR (-gammaR)"
               + 2 * m2 * r0 * r2 * cos(bR - cR)
               + 2 * l1 * m2 * r2 * cos(cR))
    A[2, 3] = (-l1**2 * m2 - m1 * r1**2 - m2 * r2**2 + (-l1 * m2 * r0 - m1 * r0 * r1) * cos(bL)
               - m2 * r0 * r2 * cos(bL - cL) - 2 * l1 * m2 * r2 * cos(cL))
    # beta_B, m_varrho in the report: read as betaR, m2
    A[2, 4] = (-l1**2 * m2 - m1 * r1**2 - m2 * r2**2 + (-l1 * m2 * r0 - m1 * r0 * r1) * cos(bR)
               - m2 * r0 * r2 * cos(bR - cR) - 2 * l1 * m2 * r2 * cos(cR))
    A[2, 5] = m2 * r2 * (r2 + r0 * cos(bL - cL) + l1 * cos(cL))
    A[2, 6] = m2 * r2 * (r2 + r0 * cos(bR - cR) + l1 * cos(cR))

    A[3, 0] = (l1 * m2 + m1 * r1) * cos(a - bL) + m2 * r2 * cos(a - bL + cL)
    A[3, 1] = (-l1 * m2 - m1 * r1) * sin(a - bL) - m2 * r2 * sin(a - bL + cL)
    A[3, 2] = (-l1**2 * m2 - m1 * r1**2 - m2 * r2**2 + r0 * (-l1 * m2 - m1 * r1) * cos(bL)
               - m2 * r0 * r2 * cos(bL - cL) - 2 * l1 * m2 * r2 * cos(cL))
    A[3, 3] = l1**2 * m2 + m1 * r1**2 + m2 * r2**2 + 2 * l1 * m2 * r2 * cos(cL)
    A[3, 4] = 0.0
    A[3, 5] = m2 * r2 * (-r2 - l1 * cos(cL))
    A[3, 6] = 0.0

    A[4, 0] = (l1 * m2 + m1 * r1) * cos(a - bR) + m2 * r2 * cos(a - bR + cR)
    A[4, 1] = (-l1 * m2 - m1 * r1) * sin(a - bR) - m2 * r2 * sin(a - bR + cR)
    # beta_B, gamma_B in the report: read as betaR, gammaR
    A[4, 2] = (-l1**2 * m2 - m1 * r1**2 - m2 * r2**2 + r0 * (-l1 * m2 - m1 * r1) * cos(bR)
               - m2 * r0 * r2 * cos(bR - cR) - 2 * l1 * m2 * r2 * cos(cR))
    A[4, 3] = 0.0
    A[4, 4] = l1**2 * m2 + m1 * r1**2 + m2 * r2**2 + 2 * l1 * m2 * r2 * cos(cR)
    A[4, 5] = 0.0
    A[4, 6] = m2 * r2 * (-r2 - l1 * cos(cR))

    A[5, 0] = -m2 * r2 * cos(a - bL + cL)
    A[5, 1] = m2 * r2 * sin(a - bL + cL)
    A[5, 2] = m2 * r2 * (r2 + r0 * cos(bL - cL) + l1 * cos(cL))
    A[5, 3] = m2 * r2 * (-r2 - l1 * cos(cL))
    A[5, 4] = 0.0
    A[5, 5] = m2 * r2**2
    A[5, 6] = 0.0

    A[6, 0] = -m2 * r2 * cos(a - bR + cR)
    A[6, 1] = m2 * r2 * sin(a - bR + cR)
    A[6, 2] = m2 * r2 * (r2 + r0 * cos(bR - cR) + l1 * cos(cR))
    A[6, 3] = 0.0
    A[6, 4] = m2 * r2 * (-r2 - l1 * cos(cR))
    A[6, 5] = 0.0
    A[6, 6] = m2 * r2**2
    return A
