"""Load SMPL model pickles without chumpy and without running arbitrary code.

Official SMPL ``.pkl`` files are Python-2 pickles whose arrays are partly ``chumpy.ch.Ch`` objects;
chumpy does not import on Python 3.11 / numpy >= 1.24. :class:`RestrictedUnpickler` admits only
numpy arrays and dtypes, scipy.sparse matrices (old and new module paths), and maps every
``chumpy.*`` class to :class:`ChumpyStub`, whose array is taken from its pickled state (key ``x``).
Any other global (``os.system``, ``builtins.eval``, ...) is refused before anything runs.
"""

from __future__ import annotations

import codecs
import copyreg
import io
import pickle
from typing import Any

import numpy as np
import scipy.sparse

try:  # numpy >= 2
    from numpy._core import multiarray as _multiarray
except ImportError:  # pragma: no cover - numpy 1.x
    from numpy.core import multiarray as _multiarray


class UnsafePickleError(pickle.UnpicklingError):
    """The pickle asked for a global outside the allow-list."""


class ChumpyStub:
    """Stands in for any chumpy class; keeps the pickled state so the array can be recovered."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.state: Any = None

    def __setstate__(self, state: Any) -> None:
        self.state = state

    def to_array(self) -> np.ndarray:
        state = self.state
        if isinstance(state, dict) and "x" in state:
            return np.asarray(_to_plain(state["x"]))
        raise pickle.UnpicklingError("chumpy object without an 'x' array in its state")


def _sparse_classes() -> dict[tuple[str, str], type]:
    out: dict[tuple[str, str], type] = {}
    for kind in ("csc", "csr", "coo"):
        cls = getattr(scipy.sparse, f"{kind}_matrix")
        for module in (f"scipy.sparse.{kind}", f"scipy.sparse._{kind}", "scipy.sparse"):
            out[(module, f"{kind}_matrix")] = cls
    return out


_ALLOWED: dict[tuple[str, str], Any] = {
    ("numpy", "ndarray"): np.ndarray,
    ("numpy", "dtype"): np.dtype,
    ("copyreg", "_reconstructor"): copyreg._reconstructor,
    ("builtins", "object"): object,
    ("builtins", "set"): set,
    ("builtins", "frozenset"): frozenset,
    ("_codecs", "encode"): codecs.encode,  # Python 3 protocol-2 pickles store bytes through it
    **_sparse_classes(),
}
for _mod in ("numpy.core.multiarray", "numpy._core.multiarray"):
    _ALLOWED[(_mod, "_reconstruct")] = _multiarray._reconstruct
    _ALLOWED[(_mod, "scalar")] = _multiarray.scalar
_PY2_MODULES = {"copy_reg": "copyreg", "__builtin__": "builtins"}


class RestrictedUnpickler(pickle.Unpickler):
    """Unpickler with an allow-list; see the module docstring."""

    def find_class(self, module: str, name: str) -> Any:
        module = _PY2_MODULES.get(module, module)
        if module == "chumpy" or module.startswith("chumpy."):
            return ChumpyStub
        obj = _ALLOWED.get((module, name))
        if obj is None:
            raise UnsafePickleError(
                f"refusing to load global {module}.{name} from a model pickle: only numpy arrays, "
                "scipy.sparse matrices and chumpy arrays are allowed"
            )
        return obj


def _to_plain(value: Any) -> Any:
    if isinstance(value, ChumpyStub):
        return value.to_array()
    if isinstance(value, dict):
        return {k: _to_plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(_to_plain(v) for v in value)
    return value


def load_model_pickle(data: bytes) -> dict[str, Any]:
    """Decode an SMPL-style model pickle (Python 2 or 3) into a dict of plain numpy / scipy values."""
    obj = RestrictedUnpickler(io.BytesIO(data), encoding="latin1").load()
    if not isinstance(obj, dict):
        raise pickle.UnpicklingError(f"model pickle holds a {type(obj).__name__}, expected a dict")
    return {str(k): _to_plain(v) for k, v in obj.items()}
