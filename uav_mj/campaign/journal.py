"""A campaign's results on disk: the journal, the table, and files written whole or not at all.

One JSON line per flight is appended (and fsynced) to ``results.jsonl`` by the driver, the only
writer; ``results.parquet`` is rebuilt from it at the end, on Ctrl-C and on ``--resume``. Why a
journal and not parquet directly: a parquet file is only valid once its footer is written, so it
cannot be appended to flight by flight, while a line-oriented journal survives a kill at any point
(a torn last line is dropped on reading, and cut off into ``results.jsonl.torn`` before the next
append). Parquet is what the report and users read: typed columns, nulls, one file.

This module imports nothing else of the campaign package (nor the report), so the
report reads the results through it without an import circle.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from uav_mj.errors import ConfigError

JOURNAL = "results.jsonl"
TABLE = "results.parquet"
MANIFEST = "campaign.json"


def _jsonable(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, tuple):
        return list(x)
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


# --- crash-safe files -------------------------------------------------------------------------
#
# What a crash (SIGKILL, power cut) can leave behind, and why each file is written as it is:
# the journal is append-only, one complete line per ``write`` and fsynced, so at worst its last
# line is torn (handled by :func:`_scan_journal` and :func:`_repair_journal`); every other file
# (table, plan, flight files, report) is written beside its name and renamed over it, so it is
# always the old file or the new one, never half of one.

#: How a journal row begins (``json.dumps`` of a row whose first key is ``flight_id``): where a
#: whole row starts inside a line that an older uav-mj glued onto a torn fragment.
_ROW_START = b'{"flight_id": '
#: Where the bytes cut out of the journal go (appended, never overwritten): nothing is destroyed.
TORN = JOURNAL + ".torn"
#: At most this many notes about bad journal lines per read (then a count).
_MAX_NOTES = 5


def _fsync_dir(folder: Path) -> None:
    """Make a rename in ``folder`` survive a power cut (POSIX; a no-op where it cannot be done)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # Windows cannot open a directory
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def _atomic_path(path: Path, *, durable: bool = True) -> Iterator[Path]:
    """A fresh temporary path beside ``path``, renamed over it when the block ends without error.

    A crash at any moment leaves the old file or the new one, never half of one; an error
    removes the temporary file. ``durable`` also fsyncs the file and its folder (power cuts, not
    only killed processes); the per-flight ``scenario.toml`` files skip that (10 000 fsyncs).
    The name is unique (a report may rebuild the table while the driver does) and created with
    the usual permissions (``mkstemp`` would make results readable by their owner only).
    """
    tmp = path.parent / f".{path.name}.{os.getpid()}.{os.urandom(4).hex()}.tmp"
    os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
    try:
        yield tmp
        if durable:
            fd = os.open(tmp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    if durable:
        _fsync_dir(path.parent)


def _atomic_write(path: Path, data: bytes | str, *, durable: bool = True) -> None:
    """Write ``path`` whole or not at all (see :func:`_atomic_path`)."""
    with _atomic_path(path, durable=durable) as tmp:
        tmp.write_bytes(data.encode("utf-8") if isinstance(data, str) else data)


def _parse_row(raw: bytes) -> dict[str, Any] | None:
    """A journal row, or None if ``raw`` is not one (torn, garbage, not UTF-8, no id/index)."""
    try:
        row = json.loads(raw)
    except ValueError:  # JSONDecodeError and UnicodeDecodeError
        return None
    if (
        isinstance(row, dict)
        and isinstance(row.get("flight_id"), str)
        and type(row.get("index")) is int
    ):
        return row
    return None


@dataclass
class _JournalScan:
    """What :func:`_scan_journal` found, line by line."""

    #: (line number, row, the row's bytes without newline), in file order.
    rows: list[tuple[int, dict[str, Any], bytes]] = field(default_factory=list)
    #: (line number, the bytes that are not a row, what they are), in file order.
    bad: list[tuple[int, bytes, str]] = field(default_factory=list)
    #: Byte length of the journal up to and including its last newline.
    clean_end: int = 0
    #: The bytes after the last newline, if any (a crash while the last line was written).
    tail: bytes = b""
    #: Its line number (0: the journal ends on a newline).
    tail_line: int = 0
    #: Whether ``tail`` is nevertheless a whole row (the crash came between its ``}`` and ``\n``).
    tail_is_row: bool = False


def _scan_journal(data: bytes) -> _JournalScan:
    """Split journal bytes into complete rows and what is not a row, for a crash at any byte.

    * The bytes after the last newline are the *tail*: a row cut off by a crash while it was
      written (normal: the driver is killed at any moment), or a whole row if the crash came
      just before its newline (a JSON object parses only when whole, so this is unambiguous).
    * An interior line that is not a row cannot come from a crash of this version (a row is one
      ``write``, undone if it fails): it is reported. If it ends in a whole row (an older uav-mj
      appended a row onto a torn fragment without a newline), that row is kept.
    """
    scan = _JournalScan()
    end = data.rfind(b"\n") + 1
    scan.clean_end = end
    lines = data[:end].split(b"\n")[:-1]
    scan.tail = data[end:]
    if scan.tail:
        lines.append(scan.tail)
        scan.tail_line = len(lines)
    for n, raw in enumerate(lines, start=1):
        if not raw.strip():
            continue
        torn = n == scan.tail_line
        row = _parse_row(raw)
        if row is not None:
            scan.rows.append((n, row, raw))
            scan.tail_is_row = scan.tail_is_row or torn
            continue
        k = raw.rfind(_ROW_START, 1)
        glued = _parse_row(raw[k:]) if k > 0 else None
        if glued is not None:
            what = "begins with a torn row (ignored), then a whole row (kept)"
            scan.bad.append((n, raw[:k], what))
            scan.rows.append((n, glued, raw[k:]))
            scan.tail_is_row = scan.tail_is_row or torn
        elif torn:
            scan.bad.append((n, raw, "is torn (a crash while it was written): ignored"))
        else:
            scan.bad.append((n, raw, "is not a JSON row: ignored"))
    return scan


def read_journal(out: str | Path, *, notes: bool = True) -> dict[str, dict[str, Any]]:
    """Rows of ``results.jsonl`` by flight id (the latest line of an id wins).

    Never fails on what a crash leaves: a torn last line, or any line that is not a row, is
    skipped (its flight counts as not flown, so ``--resume`` flies it again), with a one-line note
    on stderr naming the file and line unless ``notes`` is false.
    """
    path = Path(out) / JOURNAL
    rows: dict[str, dict[str, Any]] = {}
    if not path.exists():
        return rows
    scan = _scan_journal(path.read_bytes())
    for _, row, _ in scan.rows:
        rows[row["flight_id"]] = row
    if notes and scan.bad:
        for n, _, what in scan.bad[:_MAX_NOTES]:
            print(
                f"uav-mj: note: {path}: line {n} {what}; --resume flies a flight without a "
                f"row again and moves such bytes to {TORN}",
                file=sys.stderr,
            )
        if len(scan.bad) > _MAX_NOTES:
            print(
                f"uav-mj: note: {path}: {len(scan.bad) - _MAX_NOTES} more lines are not rows",
                file=sys.stderr,
            )
    return rows


def _repair_journal(out: Path) -> None:
    """Before the driver appends: make the journal hold only complete rows, ending on a newline.

    Without this the first new row would be glued onto a torn last line, and that line (a row
    lost) would make the journal unreadable for every later read. What is cut out is appended
    (and fsynced) to ``results.jsonl.torn`` before the journal changes: a crash in between
    leaves a duplicate there, never a loss. A torn tail is truncated at the last newline (the
    usual case, cheap); a tail that is a whole row gets its newline; bad interior lines (not
    produced by a crash of this version) make the journal be rewritten, atomically.
    """
    path = out / JOURNAL
    if not path.exists():
        return
    data = path.read_bytes()
    scan = _scan_journal(data)
    if not scan.bad and not scan.tail:
        return
    if scan.bad:
        fd = os.open(out / TORN, os.O_WRONLY | os.O_APPEND | os.O_CREAT | _O_BINARY, 0o666)
        try:
            _write_all(fd, b"".join(raw + b"\n" for _, raw, _ in scan.bad))
            os.fsync(fd)
        finally:
            os.close(fd)
    if any(n != scan.tail_line for n, _, _ in scan.bad) or (scan.tail_is_row and scan.bad):
        # a bad interior line, or a torn fragment glued before a whole last row: neither can
        # be cut off the end, so the journal is rewritten from its rows (in their order)
        _atomic_write(path, b"".join(raw + b"\n" for _, _, raw in scan.rows))
        return
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | _O_BINARY)
    try:
        if scan.tail_is_row:
            _write_all(fd, b"\n")
        else:
            os.ftruncate(fd, scan.clean_end)
        os.fsync(fd)
    finally:
        os.close(fd)


def _column(values: list[Any]) -> Any:
    import pyarrow as pa

    try:
        return pa.array(values)
    except (pa.ArrowInvalid, pa.ArrowTypeError, TypeError, ValueError):
        # mixed types in one column (e.g. an axis over tables): keep them, as JSON text
        return pa.array([None if v is None else json.dumps(v, default=_jsonable) for v in values])


def write_table(out: str | Path, columns: Iterable[str] | None = None) -> int:
    """Rebuild ``results.parquet`` from the journal (atomically); returns the row count."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    out = Path(out)
    rows = sorted(read_journal(out).values(), key=lambda r: r["index"])
    if columns is None:
        man = out / MANIFEST
        columns = json.loads(man.read_text())["columns"] if man.exists() else None
    cols = list(columns) if columns else list(dict.fromkeys(k for r in rows for k in r))
    extra = [k for r in rows for k in r if k not in cols]
    cols += list(dict.fromkeys(extra))
    table = pa.table({c: _column([r.get(c) for r in rows]) for c in cols})
    with _atomic_path(out / TABLE) as tmp:
        pq.write_table(table, tmp)
    return len(rows)


def read_table(out: str | Path) -> list[dict[str, Any]]:
    """The results as a list of row dicts, from ``results.parquet`` (rebuilt if stale)."""
    import pyarrow.parquet as pq

    out = Path(out)
    table, journal = out / TABLE, out / JOURNAL
    if journal.exists() and (
        not table.exists() or journal.stat().st_mtime_ns > table.stat().st_mtime_ns
    ):
        write_table(out)
    if not table.exists():
        raise ConfigError(f"no results in {out} (neither {TABLE} nor {JOURNAL})")
    return pq.read_table(table).to_pylist()


#: Windows would translate newlines in a file opened with os.open without it.
_O_BINARY = getattr(os, "O_BINARY", 0)


def _write_all(fd: int, data: bytes) -> None:
    """``os.write`` until all of ``data`` is written (a regular file takes it in one call)."""
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view) :]


class _Journal:
    """The driver's appender of ``results.jsonl``: one complete line per row, fsynced.

    Opened after :func:`_repair_journal`, so the first row starts a clean line. A row is one
    ``write`` of the whole line on an ``O_APPEND`` descriptor (no buffer that could flush half
    a line); if that write fails part-way (disk full), the partial line is truncated away so
    the journal still ends on a row.
    """

    def __init__(self, out: Path):
        self.out = out
        _repair_journal(out)
        flags = os.O_WRONLY | os.O_APPEND | os.O_CREAT | _O_BINARY
        self.fd = os.open(out / JOURNAL, flags, 0o666)
        self.size = os.fstat(self.fd).st_size

    def write(self, result: dict[str, Any]) -> None:
        row = result["row"]
        folder = self.out / "flights" / row["flight_id"]
        folder.mkdir(parents=True, exist_ok=True)
        # the files first, whole and on disk: a row in the journal vouches for them
        for name, blob in result.get("files", {}).items():
            _atomic_write(folder / name, blob)
        line = (json.dumps(row, default=_jsonable) + "\n").encode("utf-8")
        try:
            _write_all(self.fd, line)
        except BaseException:
            with contextlib.suppress(OSError):
                os.ftruncate(self.fd, self.size)
            raise
        self.size += len(line)
        os.fsync(self.fd)

    def close(self) -> None:
        os.close(self.fd)
