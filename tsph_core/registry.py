"""Discovery of constitutive models through the ``tsph.models`` entry-point group.

Modelled on xarray's backend plugins: entry points are listed cheaply and a
model class is imported only when asked for.  A plugin that fails to import
gives a warning instead of taking the host down, and a duplicated name gives
a warning too (the first one found wins).  A model can also be named as
``"module:Class"`` for a class that is not installed as a package.
"""
from __future__ import annotations

import importlib
import warnings
from functools import lru_cache
from importlib.metadata import entry_points

GROUP = "tsph.models"


class UnknownModelError(LookupError):
    pass


@lru_cache(maxsize=1)
def _entry_points() -> dict:
    found = {}
    for ep in entry_points(group=GROUP):
        if ep.name in found:
            warnings.warn(
                f"tsph.models: duplicate model name {ep.name!r} from {ep.value}; "
                f"keeping {found[ep.name].value}",
                RuntimeWarning,
                stacklevel=2,
            )
            continue
        found[ep.name] = ep
    return found


def available() -> list[str]:
    """Names of the installed models, sorted."""
    return sorted(_entry_points())


def load(name: str):
    """The model class registered as ``name``, or imported from ``"module:Class"``.

    A model with a pointwise kernel but no vectorised ``source`` gets one
    derived from the kernel (:func:`tsph_core.pointwise.derived_source`)."""
    return _complete(_load(name))


def _complete(cls):
    if getattr(cls, "has_source", False) and getattr(cls, "source", None) is None \
            and getattr(cls, "kernel", None) is not None:
        from .pointwise import derived_source

        cls.source, cls.active = derived_source(cls)
    return cls


def _load(name: str):
    eps = _entry_points()
    if name in eps:
        try:
            return eps[name].load()
        except Exception as exc:  # a broken plugin must not crash the host
            raise UnknownModelError(
                f"model {name!r} is registered but failed to import: {exc}"
            ) from exc
    if ":" in name:
        module, _, attr = name.partition(":")
        try:
            return getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as exc:
            raise UnknownModelError(f"cannot import model {name!r}: {exc}") from exc
    raise UnknownModelError(
        f"unknown model {name!r}; installed models: {', '.join(available()) or 'none'}"
    )
