"""Reading input files and writing output files (atomically, deterministically, with units)."""

from __future__ import annotations

import glob
import io
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from tapeplan import FORMAT_VERSION
from tapeplan.errors import InputError
from tapeplan.interrupts import pause_point, signals_deferred


def read_input_bytes(path: Path) -> bytes:
    """The bytes of an input file; InputError naming the file if it cannot be read."""
    path = Path(path)
    pause_point("read")  # the test hook (tapeplan.interrupts): a run killed while it reads
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{path}: no such file")
    except IsADirectoryError:
        raise InputError(f"{path}: is a directory, not a file")
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})")


class AtomicOutputs:
    """Collect output files under temporary names; rename them all only on success.

    An interrupted or failed run leaves no file that a later verb could pick up::

        with AtomicOutputs(out_dir) as out:
            write_json(out.path("x.json"), doc)

    The files are renamed in the order they were asked for (a verb asks for its manifest last,
    so a run killed half-way through the renames leaves no manifest naming files it did not
    write); SIGINT and SIGTERM wait for the renames (``tapeplan.interrupts.signals_deferred``), and
    for a temporary file's creation and recording, so that none is left unrecorded.  SIGKILL
    cannot be waited for: its temporaries (``.NAME.PID.xxxxxxxx.part``, hidden, never read) stay
    until the next run that writes NAME there removes them (``_remove_orphans``: those of
    processes that no longer run).
    """

    def __init__(self, directory: Path):
        self.directory = Path(directory)
        self._pending: list[tuple[Path, Path]] = []

    def __enter__(self):
        self.directory.mkdir(parents=True, exist_ok=True)
        return self

    def path(self, name) -> Path:
        """Temporary path for ``name`` (a file name in the directory, or any path)."""
        final = Path(name) if len(Path(name).parts) > 1 else self.directory / name
        final.parent.mkdir(parents=True, exist_ok=True)
        _remove_orphans(final)
        with signals_deferred():
            fd, tmp = tempfile.mkstemp(prefix=f".{final.name}.{os.getpid()}.", suffix=".part", dir=final.parent)
            os.close(fd)
            self._pending.append((Path(tmp), final))
        return Path(tmp)

    def __exit__(self, exc_type, exc, tb):
        if exc_type is not None:
            self._discard()
            return False
        try:
            pause_point("write")  # the test hook: every file written under its temporary name
            umask = os.umask(0)
            os.umask(umask)
            with signals_deferred():
                for k, (tmp, final) in enumerate(self._pending):
                    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; outputs are ordinary files
                    os.replace(tmp, final)
                    if k == 0:
                        pause_point("commit")  # the test hook: one file renamed, the others not
        except BaseException:  # a signal before the renames, or a rename that failed
            self._discard()
            raise
        return False

    def _discard(self) -> None:
        """Remove the temporary files not renamed yet (all of them, whatever signal comes)."""
        with signals_deferred():
            for tmp, _ in self._pending:
                tmp.unlink(missing_ok=True)

    def pending_for(self, names: dict, exclude=()) -> list[tuple[str, Path]]:
        """(key, temporary path) of the files already asked for under ``names`` (key → file
        name), e.g. to record their checksums in a manifest written last."""
        tmp_of = {final.name: tmp for tmp, final in self._pending}
        return [(k, tmp_of[n]) for k, n in names.items() if k not in exclude and n in tmp_of]

    @property
    def finals(self) -> list[Path]:
        return [final for _, final in self._pending]


def _remove_orphans(final: Path) -> None:
    """Remove the temporary files for ``final`` that a killed run left (AtomicOutputs.path names
    them ``.NAME.PID.xxxxxxxx.part``): those whose process no longer runs.  A run writing the
    same file meanwhile keeps its own."""
    prefix = f".{final.name}."
    for tmp in final.parent.glob(f"{glob.escape(prefix)}*.part"):
        pid = tmp.name[len(prefix):].split(".")[0]
        if pid.isdigit() and not _running(int(pid)):
            tmp.unlink(missing_ok=True)


def _running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def to_jsonable(obj):
    """Plain JSON types from numpy values (floats rounded to 12 significant digits; NaN and
    ±inf, e.g. an edge strain that is unknown where the edge is off the part, become null:
    JSON has no NaN and strict parsers refuse it)."""
    kind = type(obj)
    # The common leaves first, by exact type (a manifest holds thousands of floats; the
    # isinstance chain and np.isfinite below cost microseconds each).
    if kind is float:
        return float(f"{obj:.12g}") if math.isfinite(obj) else None
    if kind is str or kind is int or kind is bool or obj is None:
        return obj
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        return float(f"{float(obj):.12g}") if np.isfinite(obj) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, Path):
        return obj.as_posix()
    return obj


def read_json_document(path: Path, kind: str, required: tuple[str, ...], not_json: str, wrong_kind: str) -> dict:
    """A JSON document tapeplan wrote, checked for its ``kind``, ``format_version`` and the top-level
    ``required`` keys; ``not_json`` and ``wrong_kind`` say what the file should have been."""
    try:
        doc = json.loads(read_input_bytes(path).decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise InputError(f"{path}: {not_json}")
    if not isinstance(doc, dict) or doc.get("kind") != kind:
        raise InputError(f"{path}: {wrong_kind}")
    if doc.get("format_version") != FORMAT_VERSION:
        raise InputError(f"{path}: format_version {doc.get('format_version')!r} is not {FORMAT_VERSION}")
    for key in required:
        if key not in doc:
            raise InputError(f"{path}: the field {key!r} is missing")
    return doc


def json_text(doc: dict) -> str:
    """What ``write_json`` writes of ``doc``: ``format_version`` first, numbers as ``to_jsonable``."""
    doc = {"format_version": FORMAT_VERSION, **doc}
    return json.dumps(to_jsonable(doc), indent=2, sort_keys=False, allow_nan=False) + "\n"


def write_bytes(path: Path, data: bytes) -> None:
    """A binary output file (a GLB scene) as given."""
    Path(path).write_bytes(data)


def write_json(path: Path, doc: dict) -> None:
    Path(path).write_text(json_text(doc))


def write_csv(path: Path, columns: list[tuple[str, np.ndarray, str]], comment: str) -> None:
    """CSV with one ``# comment`` line (format and units), a header line, then rows.

    ``columns`` are (name, values (n,), printf format).
    """
    names = ",".join(c[0] for c in columns)
    fmt = ",".join(c[2] for c in columns)
    data = np.column_stack([np.asarray(c[1], dtype=float) for c in columns])
    with open(path, "w", newline="\n") as fh:
        fh.write(f"# {comment}\n{names}\n")
        np.savetxt(fh, data, fmt=fmt, delimiter=",")


def read_csv_columns(path: Path, unknown_allowed=frozenset()) -> dict[str, np.ndarray]:
    """Read a CSV written by :func:`write_csv` (or any CSV with a header line).

    Every value must be finite, except NaN (unknown) in the columns named in ``unknown_allowed``
    (frames.csv's edge strains where a tape edge left the part)."""
    path = Path(path)
    try:
        lines = [ln for ln in path.read_text().splitlines() if ln.strip() and not ln.startswith("#")]
    except FileNotFoundError:
        raise InputError(f"{path}: no such file")
    except (OSError, UnicodeDecodeError):
        raise InputError(f"{path}: not a readable text CSV file")
    if len(lines) < 2:
        raise InputError(f"{path}: needs a header line and at least one row")
    names = [n.strip() for n in lines[0].split(",")]
    try:
        # numpy's C reader: the same numbers as float() of each field (a trajectory has
        # ~90,000 rows: a second in a Python loop), and a ValueError on the same rows
        rows = np.loadtxt(io.StringIO("\n".join(lines[1:])), delimiter=",", dtype=float, ndmin=2)
    except ValueError:
        raise InputError(f"{path}: a row holds a value that is not a number")
    if rows.ndim != 2 or rows.shape[1] != len(names):
        raise InputError(f"{path}: rows do not have {len(names)} columns like the header")
    unknown = np.array([n in unknown_allowed for n in names])
    if not np.all(np.isfinite(rows) | (np.isnan(rows) & unknown[None, :])):
        raise InputError(f"{path}: a value is not finite")
    return {n: rows[:, i] for i, n in enumerate(names)}


def check_writable(out_dir: Path) -> None:
    """InputError unless files can be made in ``out_dir`` (made if missing)."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".tapeplan-probe.", dir=out_dir)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise InputError(f"{out_dir}: cannot write there ({exc.strerror or exc})")
