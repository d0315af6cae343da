"""The report's simulation tool (its chapter 3 and Appendix B.4): the record of a run and
its files (:mod:`.simdata`), the rollout loop every tool runs and ``simulate``
(:mod:`.rollout`), the policy names every tool takes (:mod:`.policies`), the backend rule
(:mod:`.backend`), state files (:mod:`.statefile`), the viewer and its window
(:mod:`.viewer`, :mod:`.gui`), video and pictures (:mod:`.video`), the ``biped-sim``
command (:mod:`.cli`) and the benchmark (:mod:`.bench`).

May import: everything of ``biped_env``. Controllers are found by name through the
``biped_env.controllers`` entry-point group, never imported directly.
"""
