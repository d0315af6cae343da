"""The order of the model's coordinates and constants, written down once.

The derivation (biped_env/physics/derive.py), the generated code and everything else follow it.
"""

#: Generalized coordinates q (m, m, rad, rad, rad, rad, rad).
COORDINATES = ("x0", "y0", "alpha", "betaL", "betaR", "gammaL", "gammaR")
#: Constants p of the generated functions (m, m, m, m, m, m, kg, kg, kg, m/s^2).
CONSTANTS = ("l0", "l1", "l2", "r0", "r1", "r2", "m0", "m1", "m2", "g")
