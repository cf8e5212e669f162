"""numba's cache validates a kernel against its own file only; qp_gaze stamps its kernels with
a digest of the whole package (qp_gaze/jit_cache.py), so an edited callee in another file is
never run stale."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CALLEE = "from numba import njit\n\n\n@njit(cache=True)\ndef g():\n    return {value}\n"
CALLER = ("from numba import njit\n\nfrom pkg.a import g\n\n\n@njit(cache=True)\ndef f():\n"
          "    return g() + 0\n")


def _run(tmp: Path, stamped: bool) -> int:
    script = textwrap.dedent(f"""
        import importlib.util, sys
        from pathlib import Path
        sys.path.insert(0, {str(tmp)!r})
        if {stamped!r}:  # the module alone, by its path (qp_gaze's __init__ is slow to import)
            spec = importlib.util.spec_from_file_location(
                "jit_cache", {str(ROOT / "qp_gaze" / "jit_cache.py")!r})
            jit_cache = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(jit_cache)  # stamps its own folder's kernels, and:
            jit_cache.install(Path({str(tmp / "pkg")!r}).resolve())
        import pkg.b
        print(pkg.b.f())
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         check=True, timeout=120)
    return int(out.stdout.split()[-1])


def _package(tmp: Path) -> Path:
    pkg = tmp / "pkg"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text(CALLEE.format(value=1))
    (pkg / "b.py").write_text(CALLER)
    return pkg


def test_an_edited_callee_in_another_file_is_compiled_afresh(tmp_path):
    pkg = _package(tmp_path / "stamped")
    assert _run(tmp_path / "stamped", stamped=True) == 1  # compiled and cached
    (pkg / "a.py").write_text(CALLEE.format(value=2))  # b.py, the cached caller, unchanged
    assert _run(tmp_path / "stamped", stamped=True) == 2


def test_numba_alone_runs_the_stale_callee(tmp_path):
    """The failure the stamp exists for (numba 0.68): if this starts to fail, numba tracks
    its kernels' callees itself and qp_gaze/jit_cache.py can go."""
    pkg = _package(tmp_path / "plain")
    assert _run(tmp_path / "plain", stamped=False) == 1
    (pkg / "a.py").write_text(CALLEE.format(value=2))
    assert _run(tmp_path / "plain", stamped=False) == 1  # stale: the old g, inlined in f


def test_qp_gazes_kernels_carry_the_package_stamp():
    from qp_gaze.jit_cache import package_digest
    from qp_gaze.perception import pipeline

    loc = pipeline.stereo_frame._cache._impl.locator
    assert loc.get_source_stamp() == package_digest()
