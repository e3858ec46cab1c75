"""Where numba keeps this project's machine code: a folder named by a hash of its sources.

numba's on-disk cache checks only the file that defines a function. A function that calls one
defined in another file keeps its old machine code after that other file changes: the compiled
stages after an edit of ``uav_mj/sensors.py``, ``controllers/ftsmc.py``'s ``step`` after an
edit of ``controllers/smc.py``. Nothing would warn; the flight would fly the old law. So the
cache folder is named by a hash of every Python source of ``uav_mj`` and ``controllers`` and of
the numba version (:func:`sources_digest`). An edit anywhere in them gives a fresh folder, and
the functions a process uses compile again (seconds to a minute), never stale code.

The folder is ``$NUMBA_CACHE_DIR/<digest>`` when ``NUMBA_CACHE_DIR`` is set, else
``$XDG_CACHE_HOME/uav_mj/numba/<digest>`` (``~/.cache/uav_mj/numba/<digest>``); in the default
place, only the three most recent digests are kept. :func:`configure` runs when ``uav_mj`` is
imported (``controllers`` imports it first too), before any kernel module defines a cached
function. It also exports the folder, so pool workers and other child processes use it.
A researcher's kernel outside the project is covered for its own file by numba and for the
compiled callback by :func:`uav_mj.fastpath.codegen._sources_digest`; a helper module it
imports from a third file is not (``controllers/README.md``).
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.metadata
import importlib.util
import os
import shutil
import sys
import warnings
from pathlib import Path

_KEEP = 3  #: digest folders kept in the default place


def _package_dirs() -> list[Path]:
    dirs = [Path(__file__).resolve().parent]
    spec = importlib.util.find_spec("controllers")
    if spec is not None and spec.origin:
        dirs.append(Path(spec.origin).resolve().parent)
    return dirs


def sources_digest() -> str:
    """Hash of every ``.py`` file of ``uav_mj`` and ``controllers`` and of the numba version."""
    h = hashlib.sha256()
    with contextlib.suppress(importlib.metadata.PackageNotFoundError):
        h.update(importlib.metadata.version("numba").encode())
    for root in _package_dirs():
        for f in sorted(root.rglob("*.py")):
            h.update(f.relative_to(root.parent).as_posix().encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def default_base() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "uav_mj" / "numba"


def _base() -> Path:
    """The folder the digest folders live in. A process exports it (``UAV_MJ_NUMBA_BASE``) with
    its own folder, so a child whose sources differ (edited meanwhile) still lands beside it,
    never inside it."""
    own = os.environ.get("UAV_MJ_NUMBA_BASE")
    user = os.environ.get("NUMBA_CACHE_DIR")
    if user and not (own and Path(user).parent == Path(own)):
        return Path(user)  # set by the user (or a caller), not inherited from a parent's export
    return Path(own) if own else default_base()


def numba_cache_dir() -> Path:
    """The folder this process's numba cache lives in (it may not exist yet)."""
    return _base() / sources_digest()


def _prune(base: Path, keep: Path) -> None:
    """Drop all but the ``_KEEP`` most recently used digest folders in the default place."""
    try:
        folders = sorted((p for p in base.iterdir() if p.is_dir()),
                         key=lambda p: p.stat().st_mtime, reverse=True)
    except OSError:
        return
    for old in [p for p in folders if p != keep][_KEEP - 1:]:
        shutil.rmtree(old, ignore_errors=True)


def configure() -> Path | None:
    """Point numba's cache at :func:`numba_cache_dir` (None: left where numba puts it)."""
    path = numba_cache_dir()
    try:
        path.mkdir(parents=True, exist_ok=True)
        os.utime(path)  # most recently used, for the pruning
    except OSError as exc:
        warnings.warn(f"numba cache folder {path} cannot be written ({exc}); numba's own cache "
                      "beside the sources is used, which misses edits of called files",
                      RuntimeWarning, stacklevel=2)
        return None
    if path.parent == default_base():
        _prune(path.parent, path)
    os.environ["UAV_MJ_NUMBA_BASE"] = str(path.parent)
    os.environ["NUMBA_CACHE_DIR"] = str(path)
    if "numba" in sys.modules:  # imported before uav_mj: its config read the environment already
        sys.modules["numba"].config.CACHE_DIR = str(path)
    return path
