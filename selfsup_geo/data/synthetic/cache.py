"""``RenderCache``: rendered samples of the synthetic world, stored once on disk and read back instead of re-rendered.

A sample of ``SyntheticStreetDataset`` is a pure function of its options, its index and the code that renders it,
so it can be stored under a key made of those and read back by any later run, sweep job or worker. The layout:

    <root>/<key>/key.json           the options and code version the key stands for (for people, not read back)
    <root>/<key>/<index:07d>.zip    one sample: a ZIP archive (stored, not deflated) of encoded arrays

``key`` is ``<split>-<H>x<W>-<digest>``, where the digest is a SHA-256 of the sample options, the code version
(:func:`code_version`: a hash of the world's sources), :data:`FORMAT_VERSION` and the codec. A change in any of
them is a new directory; old ones are never read again (delete them to free the space).

Encodings, all lossless, chosen by the cache's ``codec``: ``"compressed"`` (the default) stores uint8 images (H,W,3)
as PNG (OpenCV) and float arrays as zlib-compressed byte planes (the bytes of every element regrouped by
significance first, which compresses floats about twice as well as plain zlib); ``"raw"`` stores every array's
bytes as they are (3.7x the disk of ``"compressed"``, and nothing to decode: PNG and zlib decoding are about 90% of
reading a compressed entry). A decoded entry equals what was stored bit for bit, whatever the codec. Every member
carries the ZIP CRC-32, and an entry whose archive, members, names, shapes or dtypes do not match the expected
layout is reported as corrupt: the caller (:meth:`RenderCache.get`) warns with the file's path, re-renders and
rewrites it.

Writes are atomic: a sample is written to a temporary file in the same directory and moved into place with
``os.replace``, so concurrent writers (DataLoader workers, sweep jobs, DDP ranks) filling the same entries never
let a reader see a partial file; the last writer wins, and all of them write the same content.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import tempfile
import warnings
import zipfile
import zlib
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path

import cv2
import numpy as np

FORMAT_VERSION = 1  # bump when the file layout or an encoding changes
PACKAGE_DIR = Path(__file__).resolve().parent
# Modules of the package that do not take part in producing a sample (their edits keep the cache valid). This file
# stores samples but does not make them: a change of what it writes is a FORMAT_VERSION bump.
NOT_IN_SAMPLES = frozenset({"__main__.py", "preview.py", "cache.py"})
_ZLIB_LEVEL = 1  # a miss pays the encoding: level 6 took 2.3x the time of 1 for 16% smaller float members
CODECS = ("compressed", "raw")

Layout = Mapping[str, tuple[tuple[int, ...], str]]  # name -> (shape, dtype), dtype "uint8" (an image) or "float32"


class RenderCacheWarning(UserWarning):
    """A cache entry was corrupt (and is re-rendered) or could not be written (the run goes on without it)."""


class CorruptEntry(Exception):
    """A cache file that cannot be trusted; the message says why."""


def code_version(package_dir: str | os.PathLike = PACKAGE_DIR, extra: Iterable[str] = ()) -> str:
    """SHA-256 (hex) of the sources of the modules that produce a sample: every ``*.py`` of ``package_dir`` but
    :data:`NOT_IN_SAMPLES`, by name and content, plus the strings of ``extra`` (sources or versions from elsewhere).

    New modules count as soon as they exist, so an edit anywhere in the renderer makes the old cache stale.
    """
    files = sorted(p for p in Path(package_dir).glob("*.py") if p.name not in NOT_IN_SAMPLES)
    if not files:
        raise ValueError(f"no Python sources found in {package_dir}: cannot version the render cache")
    digest = hashlib.sha256()
    for path in files:
        source = path.read_bytes()
        digest.update(f"{path.name}\0{len(source)}\0".encode())
        digest.update(source)
    for text in extra:
        data = text.encode()
        digest.update(f"extra\0{len(data)}\0".encode())
        digest.update(data)
    return digest.hexdigest()


def check_codec(codec: object) -> str:
    """``codec`` if it is one of :data:`CODECS`, else a ValueError that names it."""
    if codec not in CODECS:
        raise ValueError(f"render cache codec must be one of {list(CODECS)}, got {codec!r}")
    return str(codec)


def cache_key(split: str, height: int, width: int, options: Mapping[str, object], version: str,
              codec: str = "compressed") -> str:
    """Directory name of a dataset's entries: readable prefix, then a digest of everything that changes a sample
    and of the codec that stores it."""
    payload = json.dumps(
        {"format": FORMAT_VERSION, "code": version, "codec": check_codec(codec), "split": split, "height": height,
         "width": width, "options": dict(options)},
        sort_keys=True,
    )  # fmt: skip
    return f"{split}-{height}x{width}-{hashlib.sha256(payload.encode()).hexdigest()[:20]}"


def _encode(array: np.ndarray, codec: str = "compressed") -> tuple[str, bytes]:
    if codec == "raw":
        return "raw", np.ascontiguousarray(array).tobytes()
    if array.dtype == np.uint8:
        ok, png = cv2.imencode(".png", array)
        if not ok:
            raise ValueError(f"PNG encoding failed for an array of shape {array.shape}")
        return "png", png.tobytes()
    elements = np.ascontiguousarray(array).view(np.uint8).reshape(-1, array.dtype.itemsize)
    planes = np.empty(elements.shape[::-1], np.uint8)
    for k in range(array.dtype.itemsize):  # byte k of every element, one plane at a time (4x a strided transpose)
        planes[k] = elements[:, k]
    return "planes-zlib", zlib.compress(planes.tobytes(), _ZLIB_LEVEL)


def _decode(codec: str, data: bytes, shape: tuple[int, ...], dtype: np.dtype) -> np.ndarray:
    if codec == "raw":
        if len(data) != int(np.prod(shape)) * dtype.itemsize:
            raise CorruptEntry(f"raw member holds {len(data)} bytes, expected {int(np.prod(shape)) * dtype.itemsize}")
        return np.frombuffer(data, dtype).reshape(shape).copy()  # a copy: writable, as the other codecs' arrays
    if codec == "png":
        array = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
        if array is None or array.dtype != dtype or array.shape != shape:
            got = None if array is None else (array.shape, array.dtype)
            raise CorruptEntry(f"PNG member does not decode to {shape} {dtype} (got {got})")
        return array
    if codec == "planes-zlib":
        raw = zlib.decompress(data)
        count = int(np.prod(shape))
        if len(raw) != count * dtype.itemsize:
            raise CorruptEntry(f"float member holds {len(raw)} bytes, expected {count * dtype.itemsize}")
        planes = np.frombuffer(raw, np.uint8).reshape(dtype.itemsize, count)
        elements = np.empty((count, dtype.itemsize), np.uint8)
        for k in range(dtype.itemsize):
            elements[:, k] = planes[k]
        return elements.view(dtype).reshape(shape)
    raise CorruptEntry(f"unknown codec {codec!r}")


class RenderCache:
    """A directory of rendered samples, one atomic file per index, valid for one key (see the module docstring).

    Args:
        root: the cache's base directory (``~`` is expanded); created on the first write.
        key: the entries' sub-directory, from :func:`cache_key`.
        layout: what every entry holds, ``{name: (shape, dtype)}``; dtype "uint8" arrays must be (H,W,3) or (H,W)
            images (stored as PNG), dtype "float32" arrays are stored exactly. An entry that differs is corrupt.
        description: written once to ``key.json`` beside the entries, to tell people what the key stands for.
        codec: how new entries are stored, ``"compressed"`` or ``"raw"`` (module docstring). Reading follows each
            member's stored codec, so an entry of either codec loads.

    The object only holds paths, so it pickles into DataLoader workers; nothing is shared between processes but
    the files.
    """

    def __init__(self, root: str | os.PathLike, key: str, layout: Layout, description: Mapping | None = None,
                 codec: str = "compressed"):
        self.codec = check_codec(codec)
        self.root = Path(root).expanduser()
        self.key = key
        self.directory = self.root / key
        self.layout = {name: (tuple(int(n) for n in shape), str(dtype)) for name, (shape, dtype) in layout.items()}
        for name, (_, dtype) in self.layout.items():
            if dtype not in ("uint8", "float32"):
                raise ValueError(f"layout of {name!r}: dtype must be uint8 or float32, got {dtype!r}")
        self.description = dict(description or {})
        self._write_failed = False

    def path(self, index: int) -> Path:
        return self.directory / f"{int(index):07d}.zip"

    def get(self, index: int, render: Callable[[int], dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
        """The entry of ``index``; on a miss or a corrupt entry (warned, naming the file) ``render(index)``, which is
        then stored. Never raises for the cache's sake: a failed write warns once and the run goes on."""
        try:
            return self.load(index)
        except FileNotFoundError:
            pass
        except CorruptEntry as err:
            warnings.warn(f"render cache: corrupt entry {self.path(index)} ({err}); re-rendering and rewriting it",
                          RenderCacheWarning, stacklevel=2)  # fmt: skip
        arrays = render(index)
        self.store(index, arrays)
        return arrays

    def load(self, index: int) -> dict[str, np.ndarray]:
        """Read entry ``index``. Raises FileNotFoundError on a miss and :class:`CorruptEntry` for anything wrong."""
        path = self.path(index)
        try:
            data = path.read_bytes()  # one read: the entry as it was when opened, whatever writers do meanwhile
        except NotADirectoryError as err:  # a miss, as FileNotFoundError: the directory cannot even exist
            raise FileNotFoundError(str(err)) from err
        except FileNotFoundError:
            raise
        except OSError as err:
            raise CorruptEntry(f"cannot read it: {err}") from err
        try:
            with zipfile.ZipFile(io.BytesIO(data)) as archive:
                header = json.loads(archive.read("layout.json"))
                if header.get("format") != FORMAT_VERSION or header.get("key") != self.key:
                    raise CorruptEntry(f"entry of format {header.get('format')!r}, key {header.get('key')!r}")
                stored = {n: (tuple(v["shape"]), v["dtype"]) for n, v in header["arrays"].items()}
                if stored != self.layout:
                    raise CorruptEntry(f"arrays {stored} differ from the expected {self.layout}")
                return {
                    name: _decode(header["arrays"][name]["codec"], archive.read(name), shape, np.dtype(dtype))
                    for name, (shape, dtype) in self.layout.items()
                }
        except CorruptEntry:
            raise
        except Exception as err:  # a truncated / garbled file: BadZipFile, zlib.error, JSON, KeyError, ...
            raise CorruptEntry(f"{type(err).__name__}: {err}") from err

    def store(self, index: int, arrays: Mapping[str, np.ndarray]) -> Path | None:
        """Write entry ``index`` atomically (temporary file + ``os.replace``). Returns its path, or None if the write
        failed (warned once per process; the cache then stops trying)."""
        if self._write_failed:
            return None
        path = self.path(index)
        try:
            data = self._serialise(arrays)
            if not self.directory.is_dir():
                self.directory.mkdir(parents=True, exist_ok=True)
                self._write_description()
            _atomic_write(path, data)
            return path
        except OSError as err:
            self._write_failed = True
            warnings.warn(f"render cache: cannot write {path} ({err}); going on without caching",
                          RenderCacheWarning, stacklevel=2)  # fmt: skip
            return None

    def _serialise(self, arrays: Mapping[str, np.ndarray]) -> bytes:
        if set(arrays) != set(self.layout):
            raise ValueError(f"arrays {sorted(arrays)} differ from the layout {sorted(self.layout)}")
        header = {"format": FORMAT_VERSION, "key": self.key, "arrays": {}}
        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w", zipfile.ZIP_STORED) as archive:
            for name, (shape, dtype) in self.layout.items():
                array = arrays[name]
                if array.shape != shape or str(array.dtype) != dtype:
                    raise ValueError(f"{name}: {array.shape} {array.dtype}, expected {shape} {dtype}")
                codec, data = _encode(array, self.codec)
                header["arrays"][name] = {"shape": list(shape), "dtype": dtype, "codec": codec}
                archive.writestr(name, data)
            archive.writestr("layout.json", json.dumps(header))
        return buffer.getvalue()

    def _write_description(self) -> None:
        path = self.directory / "key.json"
        if not path.exists():
            text = {"key": self.key, "format": FORMAT_VERSION, **self.description}
            _atomic_write(path, json.dumps(text, indent=2, sort_keys=True).encode())


def _atomic_write(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; let other users of a shared cache read it
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
