"""scipy's compiled kernels that a robot needs, without the packages around them.

A robot process calls two of scipy's C functions while it flies: ``linear_sum_assignment``
(swarm.allocation, every allocation) and the connected-component labelling behind
``scipy.ndimage.label`` (swarm.planner, every path). Importing ``scipy.optimize`` and
``scipy.ndimage`` for them costs each robot ≈ 0.5 s of CPU and ≈ 25 MB of its own memory
(their ``__init__`` pulls scipy.special, scipy.linalg, scipy.sparse, the array-API layer, …;
docs/benchmarks-footprint.md).
Here the extension module alone is loaded from scipy's folder and registered under its own name,
so a later ``import scipy.optimize`` / ``scipy.ndimage`` finds and re-exports the very same module
(the same function objects: tests/swarm/test_scipy_ext.py). If loading it alone fails (another
scipy layout), the package is imported the ordinary way: slower, the same results.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import sys
from functools import cache
from pathlib import Path
from types import ModuleType

import numpy as np


def _alone(package: str, name: str) -> ModuleType | None:
    """The compiled module ``package.name`` (``scipy.optimize``, ``_lsap``) loaded without
    importing ``package``; None where the package is imported already (then the caller imports
    the ordinary way, which costs nothing more) or the module cannot be loaded alone."""
    full = f"{package}.{name}"
    if package in sys.modules:
        return None
    if full in sys.modules:
        return sys.modules[full]
    root = importlib.util.find_spec(package.split(".")[0])  # finds scipy, imports nothing
    if root is None or not root.submodule_search_locations:
        return None
    folder = Path(list(root.submodule_search_locations)[0], *package.split(".")[1:])
    finder = importlib.machinery.FileFinder(
        str(folder), (importlib.machinery.ExtensionFileLoader, importlib.machinery.EXTENSION_SUFFIXES)
    )
    spec = finder.find_spec(full)
    if spec is None or spec.loader is None:
        return None
    try:
        module = importlib.util.module_from_spec(spec)
        sys.modules[full] = module
        spec.loader.exec_module(module)
    except ImportError:
        sys.modules.pop(full, None)
        return None
    return module


@cache
def _lsap():
    module = _alone("scipy.optimize", "_lsap")
    if module is None or not hasattr(module, "linear_sum_assignment"):
        from scipy.optimize import linear_sum_assignment  # the ordinary way, with its package

        return linear_sum_assignment
    return module.linear_sum_assignment


def linear_sum_assignment(cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``scipy.optimize.linear_sum_assignment(cost)`` (the same C function)."""
    return _lsap()(cost)


_CROSS = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], dtype=bool)


@cache
def _ni_label():
    module = _alone("scipy.ndimage", "_ni_label")
    if module is None:
        from scipy.ndimage import _ni_label  # the ordinary way, with its package

        return _ni_label
    return module


def label4(mask: np.ndarray) -> np.ndarray:
    """The 4-connected components of a 2-D boolean ``mask``: ``scipy.ndimage.label(mask)[0]``
    (int32 labels, 0 outside the mask), by the same C routine ``ndimage.label`` calls."""
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim != 2 or mask.size == 0 or mask.size >= 2**31 - 2:
        from scipy import ndimage

        return ndimage.label(mask)[0]
    try:
        out = np.empty(mask.shape, np.int32)
        _ni_label()._label(mask, _CROSS, out)
        return out
    except AttributeError:  # no private _label in this scipy: the public function
        from scipy import ndimage

        return ndimage.label(mask)[0]
