"""numba's cache after an edit of a file the compiled ANNIBOCC step is built from.

numba keys a cached function on its own file only; the step (``controllers/
_annibocc_kernel.py``) has rbf's ``activation``, eq. (7) and the law's functions compiled
into its entries. A developer who edits only ``rbf.py`` of an editable install must get
the edited activation from the next process, not the cached old one.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from controllers import _annibocc_kernel

pytestmark = pytest.mark.skipif(not _annibocc_kernel.AVAILABLE, reason="needs numba")

ROOT = Path(__file__).resolve().parents[1]

#: One call of the step's fused activation loop (kernel file) on three exponents.
SCRIPT = """
import json
import numpy as np
import controllers
from controllers import _annibocc_kernel as k, rbf
feat = np.zeros((17, 3))
feat[16] = [-0.5, -1.0, -2.0]
s = np.zeros(3)
k._activations(feat, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, s)
print(json.dumps({"file": controllers.__file__, "s": s.tolist(),
                  "python": [rbf.activation(e) for e in feat[16]],
                  "hits": sum(k._activations.stats.cache_hits.values())}))
"""


def _run(root: Path) -> dict:
    """The script in a fresh interpreter that imports ``root``'s copy of the package."""
    env = {**os.environ, "PYTHONPATH": str(root), "NUMBA_CACHE_DIR": str(root / "nbcache")}
    out = subprocess.run([sys.executable, "-c", SCRIPT], cwd=root, env=env, check=True,
                         capture_output=True, text=True, timeout=600)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_an_edit_of_rbf_alone_reaches_the_cached_step(tmp_path: Path) -> None:
    shutil.copytree(ROOT / "controllers", tmp_path / "controllers",
                    ignore=shutil.ignore_patterns("__pycache__"))
    first = _run(tmp_path)
    assert Path(first["file"]).parent == tmp_path / "controllers"
    assert first["s"] == pytest.approx(first["python"], rel=1e-12)
    again = _run(tmp_path)
    assert again["hits"] > 0, "the step is no longer loaded from numba's cache"
    assert again["s"] == first["s"]

    rbf = tmp_path / "controllers" / "rbf.py"
    text = rbf.read_text()
    old = "    return s if e > EXP_CUTOFF else 0.0\n"
    assert text.count(old) == 1
    rbf.write_text(text.replace(old, "    return 2.0 * s if e > EXP_CUTOFF else 0.0\n"))
    edited = _run(tmp_path)
    assert edited["python"] == pytest.approx([2.0 * v for v in first["python"]], rel=1e-12)
    assert edited["s"] == pytest.approx(edited["python"], rel=1e-12), (
        "the step ran the cached activation of before the edit")


def test_the_digest_names_every_file_the_step_is_built_from() -> None:
    from controllers._jit_cache import _module_file, dependency_files

    k = _annibocc_kernel
    built_from = dependency_files(k.annibocc_step, k.annibocc_batch_step, k.reference_rows)
    hashed = {_module_file(name).resolve() for name in k.SOURCES}
    assert built_from <= hashed, sorted(str(p) for p in built_from - hashed)
    assert len(built_from) == len(hashed)


def _kernel_modules() -> list[str]:
    """The project's modules that compile with numba (their source names it)."""
    root = Path(__file__).resolve().parents[1]
    names = []
    for package in ("controllers", "twin"):
        for path in sorted((root / package).rglob("*.py")):
            if "numba" in path.read_text():
                names.append(".".join(path.relative_to(root).with_suffix("").parts))
    return names


def test_every_cached_kernel_built_from_other_files_is_keyed_on_them() -> None:
    """A cached dispatcher whose code reaches jitted functions of other files must be keyed
    on a digest of them all (the module's SOURCES): else an edit of the other file alone
    leaves the cached caller stale (numba keys it on its own file only)."""
    import importlib

    numba = pytest.importorskip("numba")
    from controllers._jit_cache import DIGEST_NAME, _module_file, dependency_files

    checked = []
    for name in _kernel_modules():
        module = importlib.import_module(name)
        for attr, value in vars(module).items():
            if not isinstance(value, numba.core.registry.CPUDispatcher):
                continue
            if type(getattr(value, "_cache", None)).__name__ in ("NullCache", "NoneType"):
                continue   # not cached: compiled afresh in each process
            func = value.py_func
            built_from = dependency_files(value)
            if built_from == {Path(func.__code__.co_filename).resolve()}:
                continue
            checked.append(f"{name}.{attr}")
            assert DIGEST_NAME in func.__code__.co_freevars, (
                f"{name}.{attr} is built from {sorted(p.name for p in built_from)} but "
                "keyed on its own file only")
            hashed = {_module_file(m).resolve() for m in getattr(module, "SOURCES", ())}
            assert built_from <= hashed, (
                f"{name}.{attr}: {sorted(p.name for p in built_from - hashed)} not in "
                f"{name}.SOURCES")
    assert "twin.plant._batch_kernel.period_start" in checked
