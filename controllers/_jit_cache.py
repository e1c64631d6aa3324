"""numba's on-disk cache keyed on every source file a compiled function is built from.

``numba.njit(cache=True)`` keys a cached function on its own source file only: the index
is dropped when that file's modification time or size changes, and numba's "Notes on
Caching" (numba 0.68) lists among the cache's limitations that a change of a symbol defined
in another file goes unseen (numba PRs 8396 and 9563 would have tracked such files; neither
was merged). A jitted function that calls a jitted function of another file has the
callee's machine code linked into its own cache entry, so after an edit of the callee's
file alone the caller keeps running the old callee, with no word. Each overload's index
key also holds a digest of the function's closure (its cells' contents, pickled): that is
where :func:`keyed` puts the digest of the dependencies' sources, so an edit of any of them
is a new key (a cache miss: compiled afresh and saved), and the old entry is no longer
read. Nothing of numba is called or patched; ``tests/test_careless_numba_cache.py`` edits a
dependency of a built cache and checks that the next process runs the new code.

Plain Python and the standard library: :mod:`controllers` and :mod:`twin` both use it.
"""

from __future__ import annotations

import hashlib
import importlib.util
import inspect
import types
from collections.abc import Callable, Iterable
from pathlib import Path

__all__ = ["dependency_files", "keyed", "source_digest"]

#: The name of the free variable that :func:`keyed` adds to a function's code.
DIGEST_NAME = "_heli2dof_sources_digest"


def _module_file(module: str) -> Path | None:
    """The source file of the importable module ``module`` (None if it has none)."""
    spec = importlib.util.find_spec(module)
    origin = None if spec is None else spec.origin
    return Path(origin) if origin and origin.endswith(".py") else None


def source_digest(*modules: str) -> str:
    """SHA-256 (hex) of the named modules' source files, name and bytes in the given order.

    Parameters
    ----------
    *modules
        Dotted module names (``"controllers.rbf"``); a module without a readable source
        file counts by its name alone.
    """
    h = hashlib.sha256()
    for name in modules:
        h.update(name.encode() + b"\0")
        path = _module_file(name)
        try:
            h.update(path.read_bytes() if path is not None else b"")
        except OSError:
            h.update(b"<unreadable>")
        h.update(b"\0")
    return h.hexdigest()


def keyed(func: types.FunctionType, digest: str) -> types.FunctionType:
    """``func`` with the same code, globals and defaults, as a closure over ``digest``.

    The code gains one free variable that it never reads (its bytecode is unchanged), so
    numba compiles the same function; numba's cache keys the overload on ``digest`` too.

    Raises
    ------
    ValueError
        ``func`` is already a closure (its cells would have to be kept in order).
    """
    code = func.__code__
    if code.co_freevars:
        raise ValueError(f"{func.__qualname__} is a closure already; key it by hand")
    out = types.FunctionType(code.replace(co_freevars=(DIGEST_NAME,)), func.__globals__,
                             func.__name__, func.__defaults__, (types.CellType(digest),))
    out.__qualname__ = func.__qualname__
    out.__doc__ = func.__doc__
    out.__module__ = func.__module__
    out.__kwdefaults__ = func.__kwdefaults__
    out.__dict__.update(func.__dict__)
    return out


def _names(code: types.CodeType) -> Iterable[str]:
    """The global names a code object and its nested code objects may read."""
    yield from code.co_names
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            yield from _names(const)


def dependency_files(*funcs: Callable) -> set[Path]:
    """The source files of ``funcs`` and of every Python function or jitted dispatcher
    (through its ``py_func``) that they name as globals, transitively: the files their
    compiled code is built from (a check that a :func:`source_digest` names them all)."""
    seen: set[int] = set()
    files: set[Path] = set()
    todo = list(funcs)
    while todo:
        func = todo.pop()
        func = getattr(func, "py_func", func)
        if not isinstance(func, types.FunctionType) or id(func) in seen:
            continue
        seen.add(id(func))
        files.add(Path(inspect.getfile(func)).resolve())
        for name in _names(func.__code__):
            value = func.__globals__.get(name)
            if isinstance(getattr(value, "py_func", value), types.FunctionType):
                todo.append(value)
    return files
