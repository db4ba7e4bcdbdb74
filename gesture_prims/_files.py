"""Atomic file output: write to a temporary file in the same folder, then rename.

A process killed while writing (SIGKILL, power loss) leaves the old file whole and at
most its temporary, ``.<name>.<random>.tmp``; `remove_stale_temporaries` clears those
when the next run writes there.

Also what the outputs are keyed by: `content_key` (a digest of settings and arrays),
`Checkpoints` (arrays kept by key), and an input's provenance (`input_files`,
`input_sha256`, `describe_input`: its files and their SHA-256)."""

import hashlib
import io
import json
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from ._errors import InputError


def _umask() -> int:
    """The process's umask, read without changing it where Linux shows it (setting it to
    read it back would briefly give other threads' new files the wrong mode)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _mode_for(path: Path) -> int:
    """The permission bits `path` gets: those of the file it replaces, else what
    ``open`` would give a new file (0o666 less the umask). `tempfile.mkstemp` makes its
    file 0o600, which would leave every output readable by its owner alone."""
    try:
        return path.stat().st_mode & 0o7777
    except OSError:
        return 0o666 & ~_umask()


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> Path:
    """Write `data` to `path` so that readers see the old file or the whole new one; the
    file gets the mode of the one it replaces, or a new file's usual mode."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, _mode_for(path))
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def write_json_atomic(path: str | os.PathLike, obj) -> Path:
    """Write `obj` as indented JSON (NaN written as null) atomically."""
    text = json.dumps(_nan_to_none(obj), indent=2, allow_nan=False) + "\n"
    return write_bytes_atomic(path, text.encode())


def _nan_to_none(obj):
    if isinstance(obj, float) and obj != obj:
        return None
    if isinstance(obj, dict):
        return {k: _nan_to_none(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_nan_to_none(v) for v in obj]
    return obj


def remove_stale_temporaries(folder: str | os.PathLike, names) -> list[Path]:
    """Remove the temporaries `write_bytes_atomic` left in `folder` for the files `names`
    (``.<name>.*.tmp``) when a writer was killed; returns what was removed. Only for a
    folder one process writes at a time (a live writer's temporary would go too)."""
    folder = Path(folder)
    removed = []
    if not folder.is_dir():
        return removed
    for name in names:
        for tmp in folder.glob(f".{name}.*.tmp"):
            if tmp.is_file() and not tmp.is_symlink():
                tmp.unlink(missing_ok=True)
                removed.append(tmp)
    return removed


def _feed_leaf(h, p) -> bool:
    """Feed one leaf part (bytes, a string, an array, a number or None) to the hash `h`,
    each with its type tag and length or dtype and shape; False if `p` is no leaf."""
    if isinstance(p, bytes | bytearray | memoryview):
        h.update(b"b%d:" % len(p))
        h.update(p)
    elif isinstance(p, str):
        data = p.encode()
        h.update(b"s%d:" % len(data))
        h.update(data)
    elif isinstance(p, np.ndarray | np.generic):
        a = np.ascontiguousarray(p)
        _feed(h, f"a{a.dtype.str}{a.shape}")
        _feed(h, a.tobytes())
    elif p is None or isinstance(p, bool | int | float):
        _feed(h, f"v{p!r}")
    else:
        return False
    return True


def _feed(h, p) -> None:
    """Feed part `p` to the hash `h`: a leaf (`_feed_leaf`), or a list, tuple or dict
    (its length, then each item; a dict's keys sorted, each key before its value)."""
    if _feed_leaf(h, p):
        return
    if isinstance(p, list | tuple):
        _feed(h, f"l{len(p)}")
        for q in p:
            _feed(h, q)
    elif isinstance(p, dict):
        _feed(h, f"d{len(p)}")
        for k in sorted(p):
            _feed(h, str(k))
            _feed(h, p[k])
    else:
        raise TypeError(f"content_key: cannot key a {type(p).__name__}")


def content_key(*parts) -> str:
    """A SHA-256 hex digest of `parts`: bytes, strings, NumPy arrays (their dtype, shape
    and bytes), numbers, None, and lists, tuples and dicts of these. Equal parts give
    equal keys; any change to a byte, a shape or a setting gives another."""
    h = hashlib.sha256()
    for part in parts:
        _feed(h, part)
    return h.hexdigest()


class Checkpoints:
    """Finished units of work kept under ``folder`` so that a resumed run redoes only
    what is missing: one ``<hash of the name>.npz`` per unit, holding its arrays, its
    name and the `content_key` of what it was made from. A unit whose file is missing,
    unreadable, of another key or another name is not there (`load` gives None), so a
    changed input or setting is recomputed, never served stale. Written atomically;
    read without pickle."""

    def __init__(self, folder: str | os.PathLike):
        self.folder = Path(folder)

    def _path(self, name: str) -> Path:
        return self.folder / (hashlib.sha256(name.encode()).hexdigest()[:24] + ".npz")

    def load(self, name: str, key: str) -> dict | None:
        """The arrays saved for `name` from `key`, or None."""
        try:
            # the file opened here, so that a damaged one is closed too (np.load given a
            # path leaves it open when the archive cannot be read)
            with open(self._path(name), "rb") as f, np.load(f, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile):
            return None  # missing, cut short or damaged: not there
        if str(arrays.pop("__key__", "")) != key or str(arrays.pop("__name__", "")) != name:
            return None
        return arrays

    def save(self, name: str, key: str, arrays: dict) -> Path:
        """Keep `arrays` (str -> array; no object arrays) as `name`'s unit from `key`."""
        if "__key__" in arrays or "__name__" in arrays:
            raise ValueError("checkpoint arrays may not be named __key__ or __name__")
        buf = io.BytesIO()
        np.savez(
            buf,
            __key__=np.array(key),
            __name__=np.array(name),
            # pyright reads the ** arrays as possibly `allow_pickle`; they are arrays
            **{k: np.asarray(v) for k, v in arrays.items()},  # pyright: ignore[reportArgumentType]
        )
        self.folder.mkdir(parents=True, exist_ok=True)
        path = self._path(name)
        remove_stale_temporaries(self.folder, (path.name,))
        return write_bytes_atomic(path, buf.getvalue())


# --- the provenance of an input: its files and their SHA-256 ------------------------------


def input_files(path: Path, top_only: bool = False, exclude: Path | None = None) -> list[Path]:
    """The files an input consists of: `path` itself if it is a file, else every file
    under it (only those directly in it with `top_only`, as an MSRC-12 folder is read),
    none inside `exclude`; sorted by their path relative to `path`, as bytes."""
    if path.is_file():
        return [path]
    found = path.iterdir() if top_only else path.rglob("*")
    files = [
        p
        for p in found
        if p.is_file() and not (exclude is not None and (exclude in p.parents or exclude == p))
    ]
    return sorted(files, key=lambda p: p.relative_to(path).as_posix().encode())


def input_sha256(path: Path, top_only: bool = False, exclude: Path | None = None) -> str:
    """SHA-256 of an input: of its bytes for a file; for a folder, of the lines
    ``<sha256 of the file>  <path relative to the folder>\n`` of its files
    (`input_files`), which is what ``cd FOLDER && find . -type f -printf '%P\n' |
    LC_ALL=C sort | xargs -d '\n' sha256sum | sha256sum`` prints. A file that cannot be
    read counts by its name and the error, so fixing it changes the hash."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: not found")

    def file_hash(f: Path) -> str:
        h = hashlib.sha256()
        try:
            with open(f, "rb") as fh:
                for block in iter(lambda fh=fh: fh.read(1 << 20), b""):
                    h.update(block)
        except OSError as err:
            return f"unreadable ({err.strerror})"
        return h.hexdigest()

    if path.is_file():
        return file_hash(path)
    h = hashlib.sha256()
    for f in input_files(path, top_only, exclude):
        h.update(f"{file_hash(f)}  {f.relative_to(path).as_posix()}\n".encode())
    return h.hexdigest()


def describe_input(source: str, path: Path, exclude: Path | None = None) -> dict:
    """The provenance of an input: the data `source` actually used (``"msrc12"``,
    ``"csv"``, ``"bvh"``, ``"dataset"``, ``"recordings"``, ``"recording"``,
    ``"simulated"``), its `path` and its `input_sha256`."""
    return {
        "source": source,
        "path": str(Path(path).resolve()),
        "sha256": input_sha256(path, source == "msrc12", exclude),
    }
