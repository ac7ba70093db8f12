"""Reading a stored JSON file, the one way every record is read: it never blocks and never recurses
without bound, and whatever is wrong with the file is a `BadFile` whose one-line message the caller prints
beside the file's name.

- only a regular file is opened (a FIFO in a cases folder would wait for a writer forever; a folder, a
  device, a dangling symlink or a symlink loop is named, not followed);
- its text is UTF-8 JSON nested at most MAX_DEPTH deep with integers of at most MAX_INT_DIGITS digits.
What a record of each kind must hold is `compare.store.records`'s job.
"""
from __future__ import annotations

import json
import os
import re
import stat
from pathlib import Path

import numpy as np


class BadFile(ValueError):
    """A stored result that cannot be used (unparseable, incomplete, non-finite, or another scheme's)."""


# A stored record nests a few levels (a case's solution, its options, a part's per-scheme tables: at most 6
# today) and holds small integers (counts, seeds). Anything deeper or longer is not a record: refused before
# Python's json recurses on it or converts it.
MAX_DEPTH = 64
MAX_INT_DIGITS = 30
_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"')
_STEP = np.zeros(256, dtype=np.int32)
_STEP[list(b"[{")], _STEP[list(b"]}")] = 1, -1


def _depth(data: bytes) -> int:
    """The deepest bracket nesting of JSON text, strings left out (vectorized: a case file is ~1 MB)."""
    if b"[" not in data and b"{" not in data:
        return 0
    bare = np.frombuffer(_STRING.sub(b'""', data), dtype=np.uint8)
    return int(np.cumsum(_STEP[bare]).max())


def _parse_int(text: str) -> int:
    if len(text.lstrip("-")) > MAX_INT_DIGITS:
        raise BadFile(f"holds an integer of {len(text.lstrip('-'))} digits (a record's are at most "
                      f"{MAX_INT_DIGITS})")
    return int(text)


def _read_bytes(path: Path) -> bytes:
    """The bytes of a regular file. Opened without blocking and checked on the open descriptor: a FIFO, a
    device, a folder or a symlink to one is refused at once (reading a FIFO would wait for a writer
    forever), and a file swapped for one between a check and the open cannot slip through."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except OSError as exc:
        if os.path.islink(path) and not os.path.exists(path):
            raise BadFile("a symlink to nothing (dangling or a loop)") from None
        raise BadFile(f"cannot be read ({exc.strerror or exc})") from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            kind = ("a FIFO" if stat.S_ISFIFO(mode) else "a folder" if stat.S_ISDIR(mode)
                    else "a socket" if stat.S_ISSOCK(mode) else "a device or special file")
            raise BadFile(f"{kind}, not a regular file")
        with os.fdopen(fd, "rb", closefd=False) as f:
            return f.read()
    except OSError as exc:
        raise BadFile(f"cannot be read ({exc.strerror or exc})") from None
    finally:
        os.close(fd)


def load_json(path: str | Path):
    """A stored JSON value, read without blocking or unbounded recursion: a regular file of UTF-8 JSON text,
    nested at most MAX_DEPTH deep, integers at most MAX_INT_DIGITS long; anything else is a BadFile.

    The depth is bounded before parsing rather than by catching RecursionError: json's recursion limit is
    the interpreter's, so a record nested just under it parses and then every function that walks it
    (canonical, plain) would raise RecursionError wherever it is walked."""
    data = _read_bytes(Path(path))
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise BadFile("not UTF-8 text") from None
    if (depth := _depth(data)) > MAX_DEPTH:
        raise BadFile(f"nested {depth} deep (a record nests at most {MAX_DEPTH})")
    try:
        return json.loads(text, parse_int=_parse_int)
    except json.JSONDecodeError as exc:
        raise BadFile(f"not valid JSON ({exc})") from None
    except RecursionError:  # not reached below MAX_DEPTH; kept so that no reading ends in a traceback
        raise BadFile("nested too deep to read") from None


def read_record(path: Path) -> dict:
    """A stored file as a JSON object (`load_json`); BadFile when it is not one."""
    rec = load_json(path)
    if not isinstance(rec, dict):
        raise BadFile("not a JSON object")
    return rec
