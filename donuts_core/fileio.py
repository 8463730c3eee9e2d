"""Writing result files so that a failure or an interrupt never leaves a half-written file."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _current_umask()


def atomic_write_with(path: str | os.PathLike, write: Callable[[str], None], suffix: str = ".tmp") -> Path:
    """Call ``write(tmp_path)`` to produce the file, then rename it onto ``path`` (e.g. a figure)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp creates 0600; give the file ordinary permissions
        os.replace(tmp, path)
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


def atomic_write_json(path: str | os.PathLike, obj: Any) -> Path:
    """Serialise ``obj`` as indented JSON and write it atomically (NaN is refused)."""
    return atomic_write_text(path, json.dumps(obj, indent=1, allow_nan=False) + "\n")


def write_csv(path: str | os.PathLike, rows: Iterable[Mapping[str, Any] | Sequence[Any]],
              fields: Sequence[str] | None = None) -> Path:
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
        values = [r.get(k, "") for k in fields] if dict_rows else list(r)
        w.writerow([cell(v) for v in values])
    return atomic_write_text(path, buf.getvalue())


def save_figure(fig: Any, path: str | os.PathLike, dpi: int = 130) -> Path:
    """Save a matplotlib figure as PNG through a temporary file and a rename."""
    return atomic_write_with(path, lambda tmp: fig.savefig(tmp, format="png", dpi=dpi, bbox_inches="tight"),
                             suffix=".png")
