"""The scratch-array layout of ``simd_prototype.py``, in a module of its own.

Numba's cache keys a compiled function by its argument types, and a namedtuple's type by its
class. ``simd_prototype.py`` runs as ``__main__``, whose classes are pickled by value into the
cache index, so a class defined there never matched the one of the next run: every run compiled
the prototype again and appended another cache entry. Defined here, the class is pickled by
reference (``benchmarks.simd_workspace.Work``) and the cache is found.
"""

from collections import namedtuple

#: the prototype's scratch arrays, batch last (shapes: ``simd_prototype.workspace``)
Work = namedtuple("Work", "M L chi qs D Dw Pm ys DY Pyy Pxy K xm ym ck inv acc sv")
