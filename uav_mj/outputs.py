"""Writing a run folder (the output contract documented in the README).

:func:`write_run` writes the files of a finished flight into a folder. :func:`claim_run_folder`
is how ``uav-mj fly --out DIR`` gets that folder (docs/outputs.md, "What --out does"): it refuses
a file, a path under a file, an unwritable place and a non-empty folder (unless ``force``, and
then only one that holds a run), takes an exclusive lock so that a second writer of the same
folder fails at once, and has the flight written into a hidden sibling staging folder that
replaces ``DIR`` as a whole only when it is complete. A flight rejected or interrupted before
that leaves ``DIR`` as it was, and no folder it created.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import math
import os
import re
import secrets
import shutil
import stat
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from uav_mj.errors import ConfigError
from uav_mj.metrics import compute_metrics
from uav_mj.scenario import dump_scenario
from uav_mj.simulation import FlightResult
from uav_mj.trace import save_trace


def json_safe(x: Any, *, inf_as_str: bool = True) -> Any:
    """A JSON-ready copy: NaN → null, ±inf → "inf"/"-inf" (or null), NumPy scalars → Python,
    keys → str. Used for metrics.json and every script's table.json."""
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        if math.isnan(x) or not inf_as_str:
            return None
        return "inf" if x > 0 else "-inf"
    if isinstance(x, dict):
        return {str(k): json_safe(v, inf_as_str=inf_as_str) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [json_safe(v, inf_as_str=inf_as_str) for v in x]
    return x


def cell(x: Any, nd: int = 3) -> str:
    """A markdown table cell: "—" for missing/non-finite, yes/no for booleans, ``nd`` decimals."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float | int):
        return f"{x:.{nd}f}"
    return str(x)


def write_json(path: str | Path, obj: Any, *, indent: int = 1, inf_as_str: bool = False) -> None:
    """Write ``obj`` as JSON (through :func:`json_safe`), with a final newline."""
    Path(path).write_text(json.dumps(json_safe(obj, inf_as_str=inf_as_str), indent=indent) + "\n")


def write_run(
    res: FlightResult,
    out_dir: str | Path,
    extra: dict[str, Any] | None = None,
    *,
    finish: Callable[[], dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """Write ``scenario.toml``, ``trace.npz``, ``metrics.json`` (and ``model.xml``) into out_dir.

    ``finish``: called after everything but ``metrics.json`` is written (the Rerun recording,
    written meanwhile in a thread, is joined there); what it returns goes into the metrics
    beside ``extra``. It is called even when a write fails, before the error propagates.
    """
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
        dump_scenario(res.scenario, out / "scenario.toml")
        save_trace(out / "trace.npz", res.trace)
        (out / "model.xml").write_text(res.model_xml)
        metrics = compute_metrics(res)
    finally:
        late = finish() if finish is not None else None
    if extra:
        metrics.update(extra)
    if late:
        metrics.update(late)
    (out / "metrics.json").write_text(json.dumps(json_safe(metrics), indent=2) + "\n")
    return metrics


#: The files a run folder can hold, in the order the CLI lists them (README "Output contract").
RUN_FILES = ("trace.npz", "metrics.json", "scenario.toml", "model.xml", "flight.rrd", "flight.mp4")


class RunFolder:
    """A run folder being written: the files go into :attr:`path` (a hidden staging sibling of
    :attr:`target`), and :meth:`publish` puts them in place of the target, as a whole."""

    def __init__(self, target: Path, path: Path, given: str):
        self.target = target
        self.path = path
        self.given = given
        self.published = False

    def error(self, exc: OSError) -> ConfigError:
        """A failed write (a full disk, a folder made read-only meanwhile) as one line."""
        why = exc.strerror or str(exc)
        return ConfigError(f"cannot write the run folder: {why}", source=self.given, key="--out")

    def files(self) -> list[str]:
        """The files written so far, contract files first, in :data:`RUN_FILES` order."""
        names = {p.name for p in self.path.iterdir()}
        return [n for n in RUN_FILES if n in names] + sorted(names - set(RUN_FILES))

    def publish(self) -> list[str]:
        """Move the staging folder into place of the target; returns the files it holds.

        An earlier run folder is renamed aside first, then removed: a reader sees the old run
        or the new one, never a mixture (between the two renames, no folder at all).
        """
        files = self.files()
        parent = self.target.parent
        aside: Path | None = None
        if _holds_cwd(self.target) and os.path.isdir(self.target):
            # `--out .` in an empty folder: replacing the folder would leave this process (and
            # the user's shell) in a deleted one; move the files in instead (it was empty, and
            # the lock keeps other writers out)
            try:
                for name in os.listdir(self.path):
                    os.rename(self.path / name, self.target / name)
                os.rmdir(self.path)
            except OSError as exc:
                raise self.error(exc) from exc
            self.published = True
            return files
        try:
            try:
                os.rename(self.path, self.target)  # no target, or an empty folder: replaced
            except OSError as exc:
                if exc.errno not in (errno.ENOTEMPTY, errno.EEXIST):
                    raise
                aside = _fresh_sibling(parent, self.target.name, "old")
                os.rename(self.target, aside)
                os.rename(self.path, self.target)
        except OSError as exc:
            raise self.error(exc) from exc
        self.published = True
        if aside is not None:
            shutil.rmtree(aside, ignore_errors=True)
        return files


def _problem(given: str, message: str) -> ConfigError:
    return ConfigError(message, source=given, key="--out")


def _check_target(target: Path, given: str, force: bool) -> None:
    """Refuse what cannot become this run folder (checked before and again under the lock)."""
    try:
        st = os.stat(target)
    except FileNotFoundError:
        return
    except NotADirectoryError:
        return  # a path under a file: _make_parents names the file
    except OSError as exc:
        raise _problem(given, f"cannot use this run folder: {exc.strerror}") from None
    if not stat.S_ISDIR(st.st_mode):
        raise _problem(given, "is a file; expected a run folder (a new or an empty folder)")
    try:
        entries = list(os.scandir(target))
    except OSError as exc:
        raise _problem(given, f"cannot read this folder: {exc.strerror}") from None
    if not entries:
        return
    if not force:
        raise _problem(
            given,
            "is not empty (an earlier run?); pass --force to replace it as a whole, "
            "or choose another --out",
        )
    # --force replaces a run, nothing else: `--out ~ --force` must not delete a home folder
    foreign = sorted(e.name for e in entries if e.name not in RUN_FILES or not e.is_file())
    if foreign:
        shown = ", ".join(foreign[:3]) + (", ..." if len(foreign) > 3 else "")
        raise _problem(
            given,
            f"--force replaces a run folder, and this folder holds other things too ({shown}); "
            "remove them or choose another --out",
        )
    if _holds_cwd(target):
        raise _problem(given, "--force would replace the folder this command runs in")


def _holds_cwd(target: Path) -> bool:
    """Whether ``target`` is the current folder or one above it."""
    try:
        cwd = os.path.realpath(os.getcwd())
    except OSError:  # the current folder was deleted
        return False
    return cwd == str(target) or cwd.startswith(str(target).rstrip(os.sep) + os.sep)


def _make_parents(parent: Path, given: str) -> list[Path]:
    """Create the missing folders above the run folder; returns those created (deepest last)."""
    missing: list[Path] = []
    p = parent
    while not os.path.lexists(p):
        missing.append(p)
        p = p.parent
    if not p.is_dir():
        raise _problem(given, f"cannot create the run folder: {p} is a file, not a folder")
    created: list[Path] = []
    for d in reversed(missing):
        try:
            os.mkdir(d)
        except FileExistsError:
            continue  # made meanwhile by someone else: not ours to remove
        except OSError as exc:
            _remove_created(created)
            raise _problem(given, f"cannot create {d}: {exc.strerror}") from None
        created.append(d)
    return created


def _remove_created(created: list[Path]) -> None:
    for d in reversed(created):
        with contextlib.suppress(OSError):  # not empty: someone else wrote there meanwhile
            os.rmdir(d)


def _fresh_sibling(parent: Path, name: str, kind: str) -> Path:
    """A new hidden sibling folder name ``.NAME.<8 hex>.KIND`` that does not exist yet."""
    while True:
        p = parent / f".{name}.{secrets.token_hex(4)}.{kind}"
        if not os.path.lexists(p):
            return p


def _sweep(parent: Path, name: str) -> None:
    """Remove staging and set-aside folders a killed writer of this run folder left behind
    (safe: whoever holds the lock is the only writer of ``name``)."""
    pat = re.compile(rf"\.{re.escape(name)}\.[0-9a-f]{{8}}\.(partial|old)")
    with contextlib.suppress(OSError):
        for e in os.scandir(parent):
            if pat.fullmatch(e.name) and e.is_dir(follow_symlinks=False):
                shutil.rmtree(e.path, ignore_errors=True)


def _lock(parent: Path, name: str, given: str) -> tuple[int, Path]:
    """Take the exclusive lock ``.NAME.lock`` beside the run folder; fail at once if held.

    ``flock`` on a sibling file, not on the folder (which is replaced by a rename). The file is
    removed on release; a writer that opened it just before is told by the inode check to open
    the new one, so two writers never hold two different lock files of one folder.
    """
    path = parent / f".{name}.lock"
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError as exc:
            raise _problem(given, f"cannot write in {parent}: {exc.strerror}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise _problem(
                given,
                f"another uav-mj process is writing this run folder (lock {path}); "
                "wait for it to finish, or choose another --out",
            ) from None
        except OSError as exc:
            os.close(fd)
            raise _problem(given, f"cannot lock {path}: {exc.strerror}") from None
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            return fd, path
        os.close(fd)  # released and removed by its previous holder meanwhile: take the new one


def _unlock(fd: int, path: Path) -> None:
    with contextlib.suppress(FileNotFoundError):
        os.unlink(path)  # while still holding it (see _lock)
    os.close(fd)


@contextlib.contextmanager
def folder_lock(out: str | Path) -> Iterator[None]:
    """Hold the writer's lock of the folder ``out`` (the one ``fly`` takes) for a block: a
    second process that asks for it meanwhile gets a :class:`ConfigError` at once."""
    target = Path(os.path.realpath(out))
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, path = _lock(target.parent, target.name, str(out))
    try:
        yield
    finally:
        _unlock(fd, path)


@contextlib.contextmanager
def claim_run_folder(out: str | Path, *, force: bool = False) -> Iterator[RunFolder]:
    """The run folder ``out``, claimed for one flight (docs/outputs.md, "What --out does").

    Yields a :class:`RunFolder` whose :attr:`~RunFolder.path` receives the files; call
    :meth:`~RunFolder.publish` when the run is complete. Leaving the block without publishing
    (an error, Ctrl-C) removes the staging folder and the parent folders this call created:
    ``out`` is left as it was. Every refusal is a :class:`ConfigError` naming the folder.
    """
    given = str(out)
    target = Path(os.path.realpath(out))  # a link to a folder: the folder it names
    if target == target.parent:
        raise _problem(given, "is the root of the file system; expected a run folder")
    _check_target(target, given, force)
    created = _make_parents(target.parent, given)
    rf: RunFolder | None = None
    try:
        fd, lock_path = _lock(target.parent, target.name, given)
        try:
            _check_target(target, given, force)  # another writer may have finished meanwhile
            _sweep(target.parent, target.name)
            stage = _fresh_sibling(target.parent, target.name, "partial")
            try:
                os.mkdir(stage)
            except OSError as exc:
                raise _problem(given, f"cannot write in {target.parent}: {exc.strerror}") from None
            rf = RunFolder(target, stage, given)
            try:
                yield rf
            finally:
                if not rf.published:
                    shutil.rmtree(stage, ignore_errors=True)
        finally:
            _unlock(fd, lock_path)
    finally:
        if rf is None or not rf.published:
            _remove_created(created)
