"""numba's on-disk cache, made safe for kernels that call kernels in other files.

numba (0.68) validates a cached kernel against the source of *its own file* only, yet it compiles
the njit functions it calls into it. A cached kernel whose callee lives in another module — e.g.
``perception.pipeline.stereo_frame`` calling ``perception.triangulate.triangulate_rays`` — keeps
running the old callee after that module changed: measured here, an edit of the triangulation
had no effect until the ``__pycache__`` folders were cleared. A user who upgrades qp_gaze, or
pulls a commit, would run stale maths without any sign of it.

So every kernel defined in qp_gaze's own files is stamped with a digest of *all* of qp_gaze's
``.py`` files instead (:func:`package_digest`): a change to any of them compiles every kernel
afresh, once; an unchanged tree reuses its caches. Where the caches live is numba's choice as
before (``NUMBA_CACHE_DIR`` if set, else the package's ``__pycache__`` if writable, else the
user's cache folder). :func:`install` puts the stamping locators in front of numba's; it must
run before any kernel is decorated: importing this module does it, and ``qp_gaze/__init__.py``
imports it first. Kernels outside
the package keep numba's own stamp — the generated soft-tick module
(:mod:`qp_gaze.kernels.soft_tick`, whose file name already hashes its dependencies) when it had
to be written to the user's cache; written under the package's ``__pycache__`` (where it can
be) it is inside the tree and stamped like the rest.
"""

from __future__ import annotations

import hashlib
from functools import cache
from pathlib import Path

from numba.core import caching

ROOT = Path(__file__).resolve().parent


def package_digest(root: Path = ROOT) -> bytes:
    """SHA-256 of every ``.py`` file under ``root`` (relative paths and contents, sorted),
    but for ``__pycache__`` folders (generated kernels live there); computed once per process
    and root (every kernel of a process gets the same stamp, even if a file changes)."""
    return _digest(Path(root).resolve())


@cache
def _digest(root: Path) -> bytes:
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        if "__pycache__" in path.relative_to(root).parts:
            continue
        h.update(str(path.relative_to(root)).encode())
        h.update(b"\0")
        h.update(path.read_bytes())
        h.update(b"\0")
    return h.digest()


def _stamped(base: type, root: Path) -> type:
    """``base`` (a numba cache locator) limited to files under ``root`` and stamped with the
    digest of the whole tree."""

    class Locator(base):  # type: ignore[misc, valid-type]
        @classmethod
        def from_function(cls, py_func, py_file):
            try:
                inside = Path(py_file).resolve().is_relative_to(root)
            except (OSError, ValueError):
                inside = False
            return super().from_function(py_func, py_file) if inside else None

        def get_source_stamp(self):
            return package_digest(root)

    Locator.__name__ = Locator.__qualname__ = f"PackageStamped{base.__name__}"
    return Locator


def install(root: Path = ROOT) -> None:
    """Stamp every kernel under ``root`` with :func:`package_digest` (idempotent).

    Should a numba release move its list of locators, every cache goes to a folder named by
    the digest instead (``NUMBA_CACHE_DIR``, or the user's cache, ``/<digest>``): as safe, only
    less tidy."""
    impl = getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl", None)
    classes = getattr(impl, "_locator_classes", None)
    if not isinstance(classes, list):
        from numba.core import config

        base = Path(config.CACHE_DIR or Path.home() / ".cache" / "qp_gaze" / "numba")
        config.CACHE_DIR = str(base / package_digest(root).hex()[:16])
        return
    if any(getattr(c, "_qp_gaze_root", None) == root for c in classes):
        return
    stamped = []
    for base in (caching.UserProvidedCacheLocator, caching.InTreeCacheLocator,
                 caching.UserWideCacheLocator):
        cls = _stamped(base, root)
        cls._qp_gaze_root = root
        stamped.append(cls)
    classes[:0] = stamped


install()
