"""The biped model: the report's chapter 2 and Appendix A-B.

Coordinates and parameters (:mod:`.coordinates`, :mod:`.params`, ``bipedparams.toml``),
grounds (:mod:`.grounds`, :mod:`.groundtable`), the equations of motion (:mod:`.derive`
writes :mod:`.generated`; :mod:`.dynamics` is their public face), the penalty laws of the
ground contact and the knee limiter (:mod:`.penalties`, with their derivatives in
:mod:`.contact` and :mod:`.knees`), the integrator's step-size and switch rules
(:mod:`.stepping`), the reference integrator (:mod:`.integrator`), the simulator with its
two backends (:mod:`.simulator`) and the accuracy scenarios (:mod:`.scenarios`);
:mod:`.compiled` is the numba kernel of the same algorithm.

May import: :mod:`biped_env.util`, numpy, scipy, numba (in :mod:`.compiled`) and sympy (in
:mod:`.derive`). Nothing of the envs, the tool, the controllers or training.
"""
