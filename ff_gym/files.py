"""Files written whole or not at all: a reader (or a crash) never sees half of one; JSON
written strict (no NaN: null).

`written_whole(path)` hands out a partial path beside `path` (``NAME.partial.SUFFIX``, so
writers that add a suffix keep it) and moves it over `path` when the block ends without an
error; on an error the partial file is removed and `path` keeps what it had. Every file the
project writes at once (summaries, tables, figures, traces, platform files, configs) goes
through it; a log written while a run goes (MCAP) is not one of those.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np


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


def strict_json(value: Any) -> Any:
    """`value` with numpy scalars and arrays as Python values and NaN/inf as None."""
    if isinstance(value, dict):
        return {key: strict_json(item) for key, item in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [strict_json(item) for item in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_json(path: Path, value: Any) -> Path:
    """`value` as strict JSON (`strict_json`), indented, written whole; returns `path`."""
    return write_text_whole(path, json.dumps(strict_json(value), indent=2, allow_nan=False) + "\n")
