"""The numba cache folder follows the sources (uav_mj/_cache.py): an edit of a *called* file
gives fresh machine code, where numba's own cache keeps the caller's old code."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

CALLER = """
from numba import njit
from pkgx.callee import g

@njit(cache=True)
def f(x):
    return 2.0 * g(x)
"""
CALLEE = """
from numba import njit

@njit(cache=True)
def g(x):
    return x + {c}
"""


def _package(root: Path, c: float) -> None:
    pkg = root / "pkgx"
    pkg.mkdir(exist_ok=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "caller.py").write_text(CALLER)
    (pkg / "callee.py").write_text(CALLEE.format(c=c))


def _run(root: Path, cache: Path, follow_sources: bool) -> float:
    """f(1.0) in a fresh process, the cache folder chosen by uav_mj._cache (over the pkgx
    sources) or numba's default (beside the sources)."""
    code = textwrap.dedent(
        f"""
        import sys
        sys.path.insert(0, {str(root)!r})
        if {follow_sources}:
            from pathlib import Path
            import uav_mj._cache as c
            c._package_dirs = lambda: [Path({str(root / "pkgx")!r})]
            c.configure()
        from pkgx.caller import f
        print(f(1.0))
        """
    )
    env = {k: v for k, v in os.environ.items()
           if k not in ("NUMBA_CACHE_DIR", "UAV_MJ_NUMBA_BASE")}
    env["XDG_CACHE_HOME"] = str(cache)
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                         text=True, cwd=REPO, env=env).stdout
    return float(out.split()[-1])


@pytest.mark.parametrize("follow_sources", [False, True])
def test_an_edit_of_a_called_file_reaches_the_caller(tmp_path: Path, follow_sources: bool) -> None:
    _package(tmp_path, 1.0)
    assert _run(tmp_path, tmp_path / "cache", follow_sources) == 4.0
    (tmp_path / "pkgx" / "callee.py").write_text(CALLEE.format(c=100.0))
    got = _run(tmp_path, tmp_path / "cache", follow_sources)
    if follow_sources:
        assert got == 202.0  # the new callee, through a fresh cache folder
    else:
        assert got == 4.0  # numba alone: the caller's cached code still holds the old callee


def test_the_project_cache_folder_is_named_by_its_sources(tmp_path: Path) -> None:
    from uav_mj import _cache

    env = {k: v for k, v in os.environ.items()
           if k not in ("NUMBA_CACHE_DIR", "UAV_MJ_NUMBA_BASE")}
    env["XDG_CACHE_HOME"] = str(tmp_path)
    code = ("import numba, uav_mj; from uav_mj.rotations import quat_to_rpy; "
            "quat_to_rpy((1.0, 0.0, 0.0, 0.0)); print(numba.config.CACHE_DIR)")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                         text=True, cwd=REPO, env=env).stdout.split()[-1]
    assert Path(out) == tmp_path / "uav_mj" / "numba" / _cache.sources_digest()
    # the function it ran is cached there, not beside the sources
    assert any(Path(out).rglob("rotations*.nbi"))
