"""Writing result files so that a failure or an interrupt never leaves a half-written file, and
checking before a long run that its outputs can be written at all."""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

from donuts_core.errors import DonutsError

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _current_umask()


def _user_error(path: Path, exc: OSError) -> OSError:
    """The same OSError, naming the user's path (not the hidden temporary file beside it)."""
    return OSError(exc.errno, exc.strerror or str(exc), str(path))  # the errno picks the subclass


def atomic_write_with(path: str | os.PathLike, write: Callable[[str], None], suffix: str = ".tmp") -> Path:
    """Call ``write(tmp_path)`` to produce the file, then rename it onto ``path`` (e.g. a figure).

    An OSError (an unwritable folder, a full disk) names ``path``, never the temporary file.
    """
    path = Path(path)
    if path.is_dir():
        raise DonutsError(f"cannot write {path}: it is a directory")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    except OSError as exc:
        raise _user_error(path, exc) from None
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp creates 0600; give the file ordinary permissions
        os.replace(tmp, path)
    except OSError as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise _user_error(path, exc) from None
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file in the same folder and a rename."""

    def write(tmp: str) -> None:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)

    return atomic_write_with(path, write)


def atomic_write_json(path: str | os.PathLike, obj: Any, indent: int | None = 1) -> Path:
    """Serialise ``obj`` as indented JSON and write it atomically (NaN is refused). ``indent=None``:
    on one line, by the C encoder (an indented document goes through Python's, 5-10 x slower),
    one top-level value or list item at a time (:func:`_compact_pieces`), so that a progress line
    (``donuts_core.progress.Stage``, a thread) is not held up for the whole of a large document."""
    if indent is not None:
        return atomic_write_text(path, json.dumps(obj, indent=indent, allow_nan=False) + "\n")

    def write(tmp: str) -> None:
        with open(tmp, "w", encoding="utf-8") as fh:
            for piece in _compact_pieces(obj):
                fh.write(piece)
            fh.write("\n")

    return atomic_write_with(path, write)


def _compact_pieces(obj: Any, depth: int = 2) -> Iterator[str]:
    """``json.dumps(obj, allow_nan=False)`` in pieces: a dict's values and a list's items are
    encoded one by one (down to ``depth`` levels), each by the C encoder; joined, the pieces are
    the one-line document ``json.dumps`` gives."""
    if depth and isinstance(obj, dict):
        yield "{"
        for i, (k, v) in enumerate(obj.items()):
            key = json.dumps({k: None})[1 : -len(": null}")]  # as json.dumps writes a non-str key
            yield ("" if i == 0 else ", ") + key + ": "
            yield from _compact_pieces(v, depth - 1)
        yield "}"
    elif depth and isinstance(obj, (list, tuple)):
        yield "["
        for i, v in enumerate(obj):
            if i:
                yield ", "
            yield from _compact_pieces(v, depth - 1)
        yield "]"
    else:
        yield json.dumps(obj, allow_nan=False)


def _nearest_existing(path: Path) -> Path:
    p = path
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _can_create_in(folder: Path) -> bool:
    """Whether a file can be created in the existing ``folder`` (tried, then removed at once:
    ``os.access`` says yes to root on a read-only file system)."""
    try:
        fd, tmp = tempfile.mkstemp(prefix=".donuts-write-check.", dir=folder)
    except OSError:
        return False
    os.close(fd)
    os.unlink(tmp)
    return True


def check_writable(
    path: str | os.PathLike | None,
    option: str,
    *,
    folder: bool = False,
    force: bool | None = None,
    parents: bool = False,
) -> None:
    """Refuse, before any work, an output that cannot be written; nothing is created.

    Args:
        path: the output (None: the option was not given, nothing to check).
        option: how the user named it (``"--out"``), for the message.
        folder: the output is a folder (an experiment's ``--out``), not a file.
        force: None: an existing file may be replaced; False: an existing file is refused
            ("pass --force"); True: it is replaced.
        parents: a file whose folder does not exist yet is allowed (a file inside an output
            folder the command creates); otherwise it is refused, since a mistyped path is likelier
            than a wish for a new folder. A folder output is always created with its parents.

    Raises:
        DonutsError: one line naming the option and the user's path.
    """
    if path is None:
        return
    p = Path(path)
    if folder:
        if p.exists() and not p.is_dir():
            raise DonutsError(f"{option} {p} is a file, not a folder; {option} names a folder (created if missing)")
        if p.is_dir():
            if not _can_create_in(p):
                raise DonutsError(f"{option} {p}: cannot write into this folder (permission denied or read-only)")
            return
    else:
        if p.is_dir():
            raise DonutsError(f"{option} {p} is a directory; {option} names a file")
        if p.exists():
            if force is False:
                raise DonutsError(f"{option} {p} exists; pass --force to replace it")
            if not os.access(p, os.W_OK) or not _can_create_in(p.parent):
                raise DonutsError(f"{option} {p}: cannot replace this file (permission denied or read-only)")
            return
        parent = p.parent
        if not parents and not parent.exists():
            raise DonutsError(f"{option} {p}: the folder {parent} does not exist (create it first)")
    base = _nearest_existing(p.parent if not folder else p)
    if not base.is_dir():
        raise DonutsError(f"{option} {p}: cannot create it, {base} is a file, not a folder")
    if not _can_create_in(base):
        raise DonutsError(f"{option} {p}: cannot create it in {base} (permission denied or read-only)")


def write_csv(
    path: str | os.PathLike, rows: Iterable[Mapping[str, Any] | Sequence[Any]], fields: Sequence[str] | None = None
) -> Path:
    """Write a CSV table atomically. ``rows`` are dicts (the header is ``fields``, default the union
    of their keys in first-seen order) or sequences (then ``fields`` is the header). Floats are
    written with full precision (``repr``)."""
    import csv
    import io

    rows = list(rows)
    dict_rows = bool(rows) and isinstance(rows[0], Mapping)
    if fields is None:
        if rows and not dict_rows:
            raise ValueError("write_csv: sequence rows need fields (the header)")
        fields = []
        for r in rows:
            for k in r:
                if k not in fields:
                    fields.append(k)

    def cell(v: Any) -> Any:
        return repr(float(v)) if isinstance(v, float) else v

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(list(fields))
    for r in rows:
        values = [cast(Mapping[str, Any], r).get(k, "") for k in fields] if dict_rows else list(r)
        w.writerow([cell(v) for v in values])
    return atomic_write_text(path, buf.getvalue())


def save_figure(fig: Figure, path: str | os.PathLike, dpi: int = 130) -> Path:
    """Save a matplotlib figure as PNG through a temporary file and a rename."""
    return atomic_write_with(
        path, lambda tmp: fig.savefig(tmp, format="png", dpi=dpi, bbox_inches="tight"), suffix=".png"
    )
