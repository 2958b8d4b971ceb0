"""Example third-party tsph models: a kernel model and a NumPy-only model.

``perzyna_drucker_prager`` (:mod:`.drucker_prager`) and
``maxwell_viscoelastic`` (:mod:`.maxwell`), registered under the
``tsph.models`` entry-point group in this package's ``pyproject.toml``.
"""
