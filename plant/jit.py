"""numba's disk cache keyed on a rig's layout, not only on the source file of the step.

numba (``@njit(cache=True)``) reuses a compiled function while the stamp of *its* source file
is unchanged. A rig's step reads its index constants (``P_G = SPEC.index("env.g")``) from the
rig's spec, another file: with the file stamp alone, a parameter added to a component's
declaration would shift every index and the cached step would still load, reading the wrong
slots. :func:`key_cache_on_layout` adds the spec's layout digest (``RigSpec.layout_key``) to
the stamp of every cached function of the calling module, so a new layout compiles afresh
and the order of the declarations is free.

The hook is numba's cache-locator chain (``numba.core.caching.CacheImpl._locator_classes``,
the same mechanism its IPython and zip-file locators use): the locator below wraps whichever
standard locator applies and changes only ``get_source_stamp``.
"""

from __future__ import annotations

from numba.core.caching import CacheImpl, _CacheLocator

_KEYS: dict[str, str] = {}


class _LayoutKeyedLocator(_CacheLocator):
    def __init__(self, inner: _CacheLocator, key: str):
        self._inner = inner
        self._key = key

    def ensure_cache_path(self):
        self._inner.ensure_cache_path()

    def get_cache_path(self):
        return self._inner.get_cache_path()

    def get_source_stamp(self):
        return (self._inner.get_source_stamp(), self._key)

    def get_disambiguator(self):
        return self._inner.get_disambiguator()

    @classmethod
    def from_function(cls, py_func, py_file):
        key = _KEYS.get(getattr(py_func, "__module__", None))
        if key is None:
            return None
        for other in CacheImpl._locator_classes:
            if other is cls:
                continue
            inner = other.from_function(py_func, py_file)
            if inner is not None:
                return cls(inner, key)
        return None


if _LayoutKeyedLocator not in CacheImpl._locator_classes:
    CacheImpl._locator_classes.insert(0, _LayoutKeyedLocator)


def key_cache_on_layout(module_name: str, key: str) -> None:
    """Key the numba cache of every ``@njit(cache=True)`` function of ``module_name`` that is
    decorated after this call on ``key`` (a rig's ``SPEC.layout_key()``)."""
    _KEYS[module_name] = key
