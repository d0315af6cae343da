"""Shared trigonometry for the generated dynamics: sines and cosines of five angles only.

The generated A(q) and b(q, qd, M, F) (:mod:`biped_env.physics.generated`) take sines and cosines of
eleven angles: alpha, the thigh and shank directions phi_i = alpha - beta_i and
psi_i = phi_i + gamma_i, and gamma_i, beta_i, beta_i - gamma_i. The last six are
differences of the first five (gamma_i = psi_i - phi_i, beta_i = alpha - phi_i,
beta_i - gamma_i = alpha - psi_i), so their sines and cosines follow from the first five's
by the angle-difference formulas: 5 sine-cosine pairs instead of 11 per evaluation.

:func:`share_trig` rewrites a generated function's source that way (its syntax tree: each
``sin(e)`` or ``cos(e)`` whose argument ``e`` is a difference of two of the five angles, or
one of them, becomes a name computed once at the top) and returns the new function, for
the compiled kernel only; the plain-Python path keeps the generated functions as they are.
The rewritten function equals the original to rounding (a few ulp). Where the source is
not as expected it returns the function unchanged.
"""

from __future__ import annotations

import ast
import inspect
import math
import textwrap
from collections.abc import Callable

#: The five base angles: name -> coefficients over (alpha, betaL, betaR, gammaL, gammaR),
#: and how each is computed from the coordinates, in the generated code's own order.
_ANGLES = ("alpha", "betaL", "betaR", "gammaL", "gammaR")
_BASE = {
    "_alpha": ((1, 0, 0, 0, 0), "alpha"),
    "_phiL": ((1, -1, 0, 0, 0), "alpha - betaL"),
    "_phiR": ((1, 0, -1, 0, 0), "alpha - betaR"),
    "_psiL": ((1, -1, 0, 1, 0), "gammaL + _phiL"),
    "_psiR": ((1, 0, -1, 0, 1), "gammaR + _phiR"),
}


def _linear(node: ast.AST, forms: dict[str, tuple]) -> tuple | None:
    """The integer coefficients of ``node`` over the five angles, or None if not linear."""
    if isinstance(node, ast.Name):
        return forms.get(node.id)
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        f = _linear(node.operand, forms)
        return None if f is None else tuple(-c for c in f)
    if isinstance(node, ast.BinOp) and isinstance(node.op, (ast.Add, ast.Sub)):
        a, b = _linear(node.left, forms), _linear(node.right, forms)
        if a is None or b is None:
            return None
        sign = 1 if isinstance(node.op, ast.Add) else -1
        return tuple(x + sign * y for x, y in zip(a, b))
    return None


def _as_difference(form: tuple) -> tuple[str, str | None] | None:
    """(u, v) with form = u - v (v None: form = u) over the base angles, or None."""
    for u, (fu, _) in _BASE.items():
        if fu == form:
            return u, None
        for v, (fv, _) in _BASE.items():
            if tuple(a - b for a, b in zip(fu, fv)) == form:
                return u, v
    return None


class _Rewrite(ast.NodeTransformer):
    def __init__(self, forms):
        self.forms = forms
        self.used: dict[str, tuple[str, str, str | None]] = {}

    def visit_Call(self, node):
        self.generic_visit(node)
        if (isinstance(node.func, ast.Name) and node.func.id in ("sin", "cos")
                and len(node.args) == 1 and not node.keywords):
            form = _linear(node.args[0], self.forms)
            pair = None if form is None else _as_difference(form)
            if pair is not None:
                name = f"_{node.func.id}_{pair[0][1:]}" + (f"_minus_{pair[1][1:]}" if pair[1] else "")
                self.used[name] = (node.func.id, pair[0], pair[1])
                return ast.copy_location(ast.Name(id=name, ctx=ast.Load()), node)
        return node


def share_trig(fn: Callable) -> Callable:
    """``fn`` (a generated function of q) with its trigonometry computed from the sines and
    cosines of the five base angles; ``fn`` itself where its source is not as expected."""
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(fn)))
    except (OSError, TypeError, SyntaxError):
        return fn
    fdef = tree.body[0]
    if not isinstance(fdef, ast.FunctionDef):
        return fn
    body = fdef.body
    forms = {a: tuple(int(i == k) for i in range(5)) for k, a in enumerate(_ANGLES)}
    # the loads of the five angles must come first, before any use
    loaded, last_load = set(), None
    for i, st in enumerate(body):
        if (isinstance(st, ast.Assign) and len(st.targets) == 1
                and isinstance(st.targets[0], ast.Name) and st.targets[0].id in _ANGLES):
            loaded.add(st.targets[0].id)
            last_load = i
    if loaded != set(_ANGLES):
        return fn
    for st in body:   # linear temporaries, in order
        if (isinstance(st, ast.Assign) and len(st.targets) == 1
                and isinstance(st.targets[0], ast.Name) and st.targets[0].id not in _ANGLES):
            f = _linear(st.value, forms)
            if f is not None:
                forms[st.targets[0].id] = f
    rw = _Rewrite(forms)
    rest = [rw.visit(st) for st in body[last_load + 1:]]
    if not rw.used:
        return fn
    prelude = [f"{name} = {expr}" for name, (_, expr) in _BASE.items()]
    for name in _BASE:
        prelude.append(f"_s{name}, _c{name} = sin({name}), cos({name})")
    for name, (kind, u, v) in sorted(rw.used.items()):
        su, cu = f"_s{u}", f"_c{u}"
        if v is None:
            prelude.append(f"{name} = {su if kind == 'sin' else cu}")
        else:
            sv, cv = f"_s{v}", f"_c{v}"
            expr = f"{su} * {cv} - {cu} * {sv}" if kind == "sin" else f"{cu} * {cv} + {su} * {sv}"
            prelude.append(f"{name} = {expr}")
    fdef.body = body[:last_load + 1] + [ast.parse(line).body[0] for line in prelude] + rest
    fdef.decorator_list = []
    ast.fix_missing_locations(tree)
    namespace = {"sin": math.sin, "cos": math.cos}
    code = compile(tree, filename=f"<share_trig {fn.__module__}.{fn.__name__}>", mode="exec")
    exec(code, namespace)
    new = namespace[fdef.name]
    new.__doc__ = fn.__doc__
    return new
