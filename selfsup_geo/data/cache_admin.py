"""Housekeeping of the render cache: list its directories and delete the stale ones.

    python -m selfsup_geo.data.cache_admin                 # every key directory, its size, current or stale
    python -m selfsup_geo.data.cache_admin --prune         # delete the stale ones
    python -m selfsup_geo.data.cache_admin --root DIR --prune --dry-run

A key directory (``<root>/<split>-<H>x<W>-<digest>/``, ``selfsup_geo.data.synthetic.cache``) is stale when its
``key.json`` names another code version of the world or another file format than this installation's: no run of
this code reads it again, since any edit of the renderer makes a new key. A directory without a readable
``key.json`` is reported as unknown and kept. Runs of older code still in progress read their (now stale)
directory: prune when they are done.

This module lives outside ``data/synthetic`` on purpose: the cache's code version hashes that package's sources.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
from pathlib import Path
from typing import NamedTuple

__all__ = ["KeyDirectory", "default_cache_root", "key_directories", "prune_stale"]


class KeyDirectory(NamedTuple):
    path: Path
    status: str  # "current", "stale" or "unknown"
    size_bytes: int


def _size(path: Path) -> int:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


def key_directories(root: str | os.PathLike, code_version: str, file_format: int) -> list[KeyDirectory]:
    """Every key directory under ``root`` with its status against (``code_version``, ``file_format``)."""
    root = Path(root).expanduser()
    if not root.is_dir():
        return []
    out = []
    for path in sorted(p for p in root.iterdir() if p.is_dir()):
        try:
            meta = json.loads((path / "key.json").read_text())
            current = meta.get("code_version") == code_version and meta.get("format") == file_format
            status = "current" if current else "stale"
        except (OSError, ValueError):
            status = "unknown"
        out.append(KeyDirectory(path, status, _size(path)))
    return out


def prune_stale(root: str | os.PathLike, code_version: str, file_format: int,
                dry_run: bool = False) -> list[KeyDirectory]:
    """Delete the stale key directories under ``root`` (none with ``dry_run``); returns them."""
    stale = [d for d in key_directories(root, code_version, file_format) if d.status == "stale"]
    if not dry_run:
        for d in stale:
            shutil.rmtree(d.path, ignore_errors=True)
    return stale


def default_cache_root() -> str | None:
    """The render cache's directory as ``conf/data/synthetic.yaml`` resolves it: ``$SELFSUP_GEO_CACHE`` if set (empty:
    None, the cache off), else ``~/.cache/selfsup_geo/render``."""
    env = os.environ.get("SELFSUP_GEO_CACHE")
    if env is not None:
        return env or None
    return os.path.expanduser("~/.cache/selfsup_geo/render")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--root", help="cache directory (default: $SELFSUP_GEO_CACHE, else ~/.cache/selfsup_geo/render)")
    parser.add_argument("--prune", action="store_true", help="delete the stale key directories")
    parser.add_argument("--dry-run", action="store_true", help="with --prune: only say what would be deleted")
    args = parser.parse_args(argv)
    root = args.root or default_cache_root()
    if root is None:
        parser.error("no cache directory: $SELFSUP_GEO_CACHE is empty (the cache is off); pass --root")
    from .synthetic.cache import FORMAT_VERSION
    from .synthetic.dataset import CODE_VERSION

    listing = key_directories(root, CODE_VERSION, FORMAT_VERSION)
    for d in listing:
        print(f"{d.status:8s} {d.size_bytes / 2**20:9.1f} MiB  {d.path}")
    if args.prune:
        removed = prune_stale(root, CODE_VERSION, FORMAT_VERSION, dry_run=args.dry_run)
        verb = "would free" if args.dry_run else "freed"
        print(f"{len(removed)} stale directories, {verb} {sum(d.size_bytes for d in removed) / 2**20:.1f} MiB")
    elif not listing:
        print(f"no cache directories under {root}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
