"""Discovery of constitutive models through the ``tsph.models`` entry-point group.

Modelled on xarray's backend plugins: entry points are listed cheaply and a
model class is imported only when asked for, then checked once against the
model contract (:func:`tsph_core.contract.check_model`).  Three ways to name
a model, in a case file's ``material.model`` or anywhere a name is taken:

``name``
    an entry point, e.g. ``"perzyna_cam_clay"``.  If two installed
    distributions register the same name, using it is an error
    (:class:`DuplicateModelError`) that lists the candidates;
``distribution:name``
    the entry point ``name`` of one distribution, e.g.
    ``"tsph:linear_elastic"`` or ``"tsph-example-models:maxwell_viscoelastic"``
    (the distribution name as pip shows it; ``-``, ``_`` and ``.`` are
    interchangeable, case is ignored);
``module:Class``
    a class imported directly, for a model that is not installed as a package.

A plugin that fails to import, or breaks the contract, is an error naming
the model and its distribution when it is used; listing the models
(:func:`available`, ``tsph models``) never imports anything.
"""
from __future__ import annotations

import importlib
import re
from functools import lru_cache
from importlib.metadata import entry_points

GROUP = "tsph.models"


class ModelError(LookupError):
    """A model that cannot be used: unknown, ambiguous, broken or off-contract."""


class UnknownModelError(ModelError):
    pass


class DuplicateModelError(ModelError):
    pass


def _normal(dist: str) -> str:
    """Distribution names compare as pip does (PEP 503)."""
    return re.sub(r"[-_.]+", "-", dist).lower()


def distribution(ep) -> str:
    """``"name version"`` of the distribution that registers entry point ``ep``."""
    dist = getattr(ep, "dist", None)
    return f"{dist.name} {dist.version}" if dist is not None else "unknown distribution"


@lru_cache(maxsize=1)
def _entry_points() -> dict:
    """Entry-point name -> every entry point registering it (several if duplicated)."""
    found: dict = {}
    for ep in entry_points(group=GROUP):
        same = found.setdefault(ep.name, [])
        if not any(e.value == ep.value and distribution(e) == distribution(ep) for e in same):
            same.append(ep)
    return found


def available() -> list[str]:
    """Names of the installed models, sorted (a duplicated name once)."""
    return sorted(_entry_points())


def candidates(name: str) -> list:
    """The entry points registering ``name`` (empty if none)."""
    return list(_entry_points().get(name, []))


def qualified(ep) -> str:
    """``distribution:name``, the unambiguous form of an entry point."""
    dist = getattr(ep, "dist", None)
    return f"{dist.name if dist is not None else '?'}:{ep.name}"


def load(name: str):
    """The model class that ``name`` designates (see the module docstring).

    The class is imported, completed (a model with a pointwise kernel but no
    vectorised ``source`` gets one derived from the kernel,
    :func:`tsph_core.pointwise.derived_source`) and checked against the
    contract once; later calls return the same class."""
    return _load_checked(name)


@lru_cache(maxsize=None)
def _load_checked(name: str):
    from .contract import check_model

    cls, origin = _resolve(name)
    cls = _complete(cls)
    check_model(cls, origin=origin)
    return cls


def clear_cache() -> None:
    """Forget discovered entry points and loaded models (after installing a plugin)."""
    _entry_points.cache_clear()
    _load_checked.cache_clear()


def _complete(cls):
    if getattr(cls, "has_source", False) and getattr(cls, "source", None) is None \
            and getattr(cls, "kernel", None) is not None \
            and not getattr(cls, "_derived_source", False):
        from .pointwise import derived_source

        cls.source, cls.active = derived_source(cls)
        cls._derived_source = True
    return cls


def _import_ep(ep):
    try:
        return ep.load()
    except Exception as exc:  # a broken plugin must not crash the host
        raise UnknownModelError(
            f"model {ep.name!r} ({distribution(ep)}) is registered as {ep.value} but failed "
            f"to import: {type(exc).__name__}: {exc}"
        ) from exc


def _resolve(name: str):
    """``(class, origin)``, origin a phrase naming where the class came from."""
    eps = _entry_points()
    if name in eps:
        found = eps[name]
        if len(found) > 1:
            raise DuplicateModelError(
                f"model name {name!r} is registered by {len(found)} distributions: "
                + "; ".join(f"{qualified(e)} ({e.value})" for e in found)
                + ". Name one of them as 'distribution:name', e.g. "
                f"model = {qualified(found[0])!r}"
            )
        return _import_ep(found[0]), f"distribution {distribution(found[0])}"
    if ":" in name:
        left, _, right = name.partition(":")
        for ep in eps.get(right, []):
            dist = getattr(ep, "dist", None)
            if dist is not None and _normal(dist.name) == _normal(left):
                return _import_ep(ep), f"distribution {distribution(ep)}"
        try:
            module = importlib.import_module(left)
        except ImportError as exc:
            raise UnknownModelError(f"cannot import model {name!r}: {exc}") from exc
        except Exception as exc:
            raise UnknownModelError(
                f"cannot import model {name!r}: importing {left} raised "
                f"{type(exc).__name__}: {exc}") from exc
        if not hasattr(module, right):
            raise UnknownModelError(f"cannot import model {name!r}: module {left} has no "
                                    f"attribute {right!r}")
        return getattr(module, right), f"{name}, from module {left}"
    raise UnknownModelError(
        f"unknown model {name!r}; installed models: {', '.join(available()) or 'none'}"
    )
