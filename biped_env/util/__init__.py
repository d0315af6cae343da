"""Small helpers every layer uses: checked values (:mod:`.checks`), TOML files
(:mod:`.tomlfile`), atomic file writes (:mod:`.atomic`), safe ``.npz`` reading (:mod:`.npz`)
and optional dependencies with the error a user meets without them (:mod:`.extras`).

May import: the standard library and numpy, and an optional extra where a helper needs it
(matplotlib for an atomic figure, tqdm for a progress bar), imported on use; nothing of
``biped_env``.
"""
