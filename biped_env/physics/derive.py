"""Derive the five-link biped's equations of motion with sympy and write them as code.

Run ``python -m biped_env.physics.derive`` to regenerate ``biped_env/physics/generated.py``; a test
regenerates it in memory and diffs it against the committed file.

The model is the seed report's (ch. 2, Appendix A): five links that are point masses at
their centres of mass, joined by frictionless joints; generalized coordinates

    q = [x0, y0, alpha, betaL, betaR, gammaL, gammaR]

(torso centre of mass, torso lean from vertical, thigh angles relative to the torso,
knee angles), moments M = [ML1, MR1, ML2, MR2] acting on betaL, betaR, gammaL, gammaR,
and tip forces F = [FLx, FLy, FRx, FRy] acting on the leg tips.
The equations are A(q) qdd = b(q, qd, M, F) with A = sum_i m_i J_i^T J_i and
b = Q(M, F) - sum_i m_i J_i^T (dJ_i/dt) qd - dV/dq (Lagrange's equations for point masses:
sum_i m_i J_i^T (dJ_i/dt) qd = dA/dt qd - dT/dq).
"""

from __future__ import annotations

import sys
from pathlib import Path

try:
    import sympy as sp
except ImportError:  # the dev extra; main() says which to install
    sp = None

from biped_env.physics.coordinates import CONSTANTS, COORDINATES

GENERATED = Path(__file__).with_name("generated.py")


def _bias(p: sp.Matrix, q, qd) -> sp.Matrix:
    """(dJ/dt) qd of a point ``p`` (2,) with J = dp/dq: its acceleration at qdd = 0. A point
    here is linear in the coordinates and in sines and cosines of angles linear in them, so
    each term c sin(theta) gives -c sin(theta) thetadot^2 (and cos likewise)."""
    out = []
    for r in range(2):
        e = sp.expand(p[r])
        total = sp.Integer(0)
        for trig in sorted(e.atoms(sp.sin, sp.cos), key=sp.default_sort_key):
            theta = trig.args[0]
            thetadot = sum(sp.diff(theta, qi) * qdi for qi, qdi in zip(q, qd))
            total += e.coeff(trig) * (-trig) * thetadot ** 2
        out.append(total)
    return sp.Matrix(out)


def _model():
    q = sp.symbols("x0 y0 alpha betaL betaR gammaL gammaR", real=True)
    qd = sp.symbols("dx0 dy0 dalpha dbetaL dbetaR dgammaL dgammaR", real=True)
    l0, l1, l2, r0, r1, r2, m0, m1, m2, g = sp.symbols(" ".join(CONSTANTS), positive=True)
    M = sp.symbols("ML1 MR1 ML2 MR2", real=True)
    F = sp.symbols("FLx FLy FRx FRy", real=True)
    x0, y0, a, bL, bR, cL, cR = q

    torso = sp.Matrix([x0, y0])
    hip = torso - r0 * sp.Matrix([sp.sin(a), sp.cos(a)])
    top = hip + l0 * sp.Matrix([sp.sin(a), sp.cos(a)])
    pts = {"torso": torso, "hip": hip, "top": top}
    masses = [(m0, torso)]
    for side, b, c in (("L", bL, cL), ("R", bR, cR)):
        phi = a - b
        psi = a - b + c
        thigh_dir = sp.Matrix([sp.sin(phi), sp.cos(phi)])
        shank_dir = sp.Matrix([sp.sin(psi), sp.cos(psi)])
        knee = hip - l1 * thigh_dir
        tip = knee - l2 * shank_dir
        masses.append((m1, hip - r1 * thigh_dir))
        masses.append((m2, knee - r2 * shank_dir))
        pts["knee" + side] = knee
        pts["tip" + side] = tip

    qv = sp.Matrix(q)
    qdv = sp.Matrix(qd)
    A = sp.zeros(7, 7)
    V = 0
    for m, p in masses:
        J = p.jacobian(qv)
        A += m * J.T * J
        V += g * m * p[1]
    A = A.applyfunc(sp.simplify)
    T = (qdv.T * A * qdv)[0] / 2

    JL = pts["tipL"].jacobian(qv)
    JR = pts["tipR"].jacobian(qv)
    Q = sp.Matrix([0, 0, 0, M[0], M[1], M[2], M[3]])
    Q += JL.T * sp.Matrix([F[0], F[1]]) + JR.T * sp.Matrix([F[2], F[3]])
    # Lagrange: d/dt(dT/dqd) - dT/dq + dV/dq = Q. For point masses d/dt(dT/dqd) - dT/dq
    # = sum_i m_i J_i^T (J_i qdd + (dJ_i/dt) qd) = A qdd + sum_i m_i J_i^T (dJ_i/dt) qd,
    # which keeps the velocity terms in the links' own form (half the operations of the
    # expanded dA/dt qd - dT/dq).
    dVdq = sp.Matrix([sp.diff(V, qi) for qi in q])
    b = Q - dVdq
    for m, p in masses:
        b -= m * p.jacobian(qv).T * _bias(p, q, qd)
    tips = sp.Matrix([pts["tipL"][0], pts["tipL"][1], pts["tipR"][0], pts["tipR"][1]])
    tipjac = sp.Matrix.vstack(JL, JR)
    # the tips' acceleration is tipjac qdd + (d tipjac / dt) qd; the second term:
    tipbias = sp.Matrix.vstack(_bias(pts["tipL"], q, qd), _bias(pts["tipR"], q, qd))
    points = sp.Matrix([[pts[k][0], pts[k][1]] for k in
                        ("top", "torso", "hip", "kneeL", "tipL", "kneeR", "tipR")])
    return dict(q=q, qd=qd, consts=(l0, l1, l2, r0, r1, r2, m0, m1, m2, g), M=M, F=F,
                A=A, b=b, tips=tips, tipjac=tipjac, tipbias=tipbias, T=T, V=V, points=points)


def _emit(name: str, doc: str, args: list[str], unpack: dict, outs: list[tuple[str, sp.Matrix]],
          lines: list[str]) -> None:
    exprs = []
    for _, mat in outs:
        exprs.extend(list(mat))
    subs, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("t"), optimizations="basic")
    lines.append(f"def {name}({', '.join(args)}):")
    lines.append(f'    """{doc}"""')
    used = set().union(*[e.free_symbols for e in reduced], *[e.free_symbols for _, e in subs])
    for arr, syms in unpack.items():
        for i, s in enumerate(syms):
            if s in used:
                lines.append(f"    {s} = {arr}[{i}]")
    for s, e in subs:
        lines.append(f"    {s} = {sp.pycode(e, fully_qualified_modules=False)}")
    k = 0
    for out, mat in outs:
        rows, cols = mat.shape
        for i in range(rows):
            for j in range(cols):
                e = reduced[k]
                k += 1
                idx = str(i * cols + j) if 1 in mat.shape else f"{i}, {j}"
                lines.append(f"    {out}[{idx}] = {sp.pycode(e, fully_qualified_modules=False)}")
    lines.append("")
    lines.append("")


def generate() -> str:
    """Return the source text of ``generated.py``."""
    m = _model()
    q, qd, c, M, F = m["q"], m["qd"], m["consts"], m["M"], m["F"]
    lines = [
        '"""Equations of motion of the five-link biped: GENERATED, do not edit.',
        "",
        "Made by ``python -m biped_env.physics.derive`` (sympy " + sp.__version__ + ") from the Lagrangian",
        "of five point-mass links; see biped_env/physics/derive.py for the model.",
        "",
        "Argument order, for every function:",
        "    q  = [" + ", ".join(COORDINATES) + "]            (m, rad)",
        "    qd = time derivatives of q, same order           (m/s, rad/s)",
        "    M  = [ML1, MR1, ML2, MR2]                         (N m)",
        "    F  = [FLx, FLy, FRx, FRy]                         (N)",
        "    p  = [" + ", ".join(CONSTANTS) + "]  (m, kg, m/s^2)",
        "Results are written into the preallocated ``out`` array (float64), so that the",
        "same functions serve the plain-Python path and the compiled one.",
        '"""',
        "",
        "from math import cos, sin",
        "",
        "",
    ]
    unpack_q = {"q": q, "p": c}
    unpack_qd = {"q": q, "qd": qd, "p": c}
    _emit("mass_matrix", "A(q), the 7 x 7 inertia matrix, into out[7, 7].",
          ["q", "p", "out"], unpack_q, [("out", m["A"])], lines)
    _emit("rhs", "b(q, qd, M, F), the right-hand side of A qdd = b, into out[7].",
          ["q", "qd", "M", "F", "p", "out"], {"q": q, "qd": qd, "M": M, "F": F, "p": c},
          [("out", m["b"])], lines)
    _emit("tip_positions", "[xL, yL, xR, yR] of the leg tips, into out[4].",
          ["q", "p", "out"], unpack_q, [("out", m["tips"])], lines)
    _emit("tip_jacobian", "d[xL, yL, xR, yR]/dq, into out[4, 7].",
          ["q", "p", "out"], unpack_q, [("out", m["tipjac"])], lines)
    _emit("tip_bias", "(d/dt tip_jacobian) qd, the tips' acceleration at qdd = 0, into out[4].",
          ["q", "qd", "p", "out"], unpack_qd, [("out", m["tipbias"])], lines)
    _emit("energy", "[kinetic, potential] energy (J; potential is zero at y = 0), into out[2].",
          ["q", "qd", "p", "out"], unpack_qd, [("out", sp.Matrix([m["T"], m["V"]]))], lines)
    _emit("link_points",
          "Points [top, torso, hip, kneeL, tipL, kneeR, tipR] as (x, y) rows, into out[7, 2].",
          ["q", "p", "out"], unpack_q, [("out", m["points"])], lines)
    while lines and lines[-1] == "":
        lines.pop()
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    if sp is None:
        from biped_env.util.extras import MissingExtra
        raise MissingExtra("sympy", "deriving the equations")
    text = generate()
    GENERATED.write_text(text)
    print(f"wrote {GENERATED} ({len(text.splitlines())} lines)")
    return 0


if __name__ == "__main__":
    from biped_env.util.extras import run_main
    sys.exit(run_main("python -m biped_env.physics.derive", main, sys.argv[1:]))
