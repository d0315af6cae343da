"""Small helpers every layer uses: checked values (:mod:`.checks`), atomic file writes
(:mod:`.atomic`), safe ``.npz`` reading (:mod:`.npz`) and optional-dependency errors
(:mod:`.extras`).

May import: the standard library and numpy only; nothing else of ``biped_env``.
"""
