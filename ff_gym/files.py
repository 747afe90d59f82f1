"""Files written whole or not at all: a reader (or a crash) never sees half of one.

`written_whole(path)` hands out a partial path beside `path` (``NAME.partial.SUFFIX``, so
writers that add a suffix keep it) and moves it over `path` when the block ends without an
error; on an error the partial file is removed and `path` keeps what it had. Every file the
project writes at once (summaries, tables, figures, traces, platform files, configs) goes
through it; a log written while a run goes (MCAP) is not one of those.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path


@contextlib.contextmanager
def written_whole(path: str | Path) -> Iterator[Path]:
    """Yield the partial path to write `path` through; it replaces `path` at the end."""
    path = Path(path)
    partial = path.with_name(f"{path.stem}.partial{path.suffix}")
    try:
        yield partial
    except BaseException:
        partial.unlink(missing_ok=True)
        raise
    os.replace(partial, path)


def write_text_whole(path: str | Path, text: str) -> Path:
    """Write `text` to `path` whole or not at all; returns `path`."""
    with written_whole(path) as partial:
        partial.write_text(text)
    return Path(path)
