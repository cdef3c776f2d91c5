"""Where files come from: robot descriptions, packaged URDFs/meshes, and the cache folder."""
from __future__ import annotations

import importlib.metadata as metadata
import os
import sys
from pathlib import Path

__all__ = ["robots_dirs", "available_hands", "find_hand_file", "find_package_share", "cache_dir", "read_text", "read_toml"]

_HAND_FILE = "hand.toml"


def robots_dirs() -> list[Path]:
    """Folders searched for robot descriptions, in order.

    ``$OMPL_HANDNET_ROBOTS`` (os.pathsep-separated) first, then the repository's ``robots/`` (source
    checkout or editable install), then ``<prefix>/share/ompl_handnet/robots`` (wheel install).
    """
    dirs: list[Path] = []
    env = os.environ.get("OMPL_HANDNET_ROBOTS")
    if env:
        dirs += [Path(p) for p in env.split(os.pathsep) if p]
    dirs.append(Path(__file__).resolve().parent.parent / "robots")
    dirs.append(Path(sys.prefix) / "share" / "ompl_handnet" / "robots")
    return [d for d in dirs if d.is_dir()]


def available_hands() -> list[str]:
    """Names of the hands that :func:`find_hand_file` can resolve."""
    names = {p.parent.name for d in robots_dirs() for p in d.glob(f"*/{_HAND_FILE}")}
    return sorted(names)


def find_hand_file(name_or_path: str | os.PathLike) -> Path:
    """Resolve a hand name (``"allegro_left"``) or a path to a ``hand.toml`` (or its folder).

    Raises
    ------
    ValueError
        If nothing matches; the message lists the known hands.
    """
    p = Path(name_or_path)
    if p.suffix == ".toml" and p.is_file():
        return p.resolve()
    if p.is_dir() and (p / _HAND_FILE).is_file():
        return (p / _HAND_FILE).resolve()
    if isinstance(name_or_path, str) and os.sep not in name_or_path:
        for d in robots_dirs():
            f = d / name_or_path / _HAND_FILE
            if f.is_file():
                return f.resolve()
    raise ValueError(
        f"unknown hand {str(name_or_path)!r}: not a hand name nor a path to a {_HAND_FILE}; "
        f"known hands: {', '.join(available_hands()) or 'none'}"
    )


def find_package_share(distribution: str, relative: str) -> tuple[Path, Path]:
    """Locate ``relative`` (e.g. a URDF) inside the data files of an installed distribution.

    Returns ``(file, share_root)`` where ``share_root`` is the folder that ROS ``package://`` URIs
    resolve against (the parent of the package's own share folder). Found at run time from the
    installed distribution's file list: no absolute paths are stored anywhere.
    """
    try:
        dist = metadata.distribution(distribution)
    except metadata.PackageNotFoundError as e:
        raise ValueError(f"the Python distribution {distribution!r} is not installed") from e
    rel = relative.strip("/")
    for f in dist.files or ():
        s = f.as_posix()
        if s.endswith(rel) and (len(s) == len(rel) or s[-len(rel) - 1] == "/"):
            path = Path(dist.locate_file(f)).resolve()
            # .../share/<package>/<relative>: the share root is two levels above <relative>'s start
            pkg_dir = Path(str(path)[: -len(rel)]).resolve()
            return path, pkg_dir.parent
    raise ValueError(f"{relative!r} not found in the installed distribution {distribution!r}")


def cache_dir(*parts: str) -> Path:
    """The cache folder (created on demand): ``$OMPL_HANDNET_CACHE`` or ``~/.cache/ompl_handnet``."""
    root = os.environ.get("OMPL_HANDNET_CACHE")
    base = Path(root) if root else Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "ompl_handnet"
    d = base.joinpath(*parts)
    d.mkdir(parents=True, exist_ok=True)
    return d


def read_text(path: str | os.PathLike, what: str = "file") -> str:
    """The text of ``path`` (UTF-8, a BOM allowed). A missing, unreadable, binary or non-UTF-8 file is a
    ``ValueError`` naming ``what`` (e.g. "scene file") and the file."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise ValueError(f"cannot read {what} {p}: no such file") from None
    except IsADirectoryError:
        raise ValueError(f"cannot read {what} {p}: it is a folder") from None
    except OSError as e:
        raise ValueError(f"cannot read {what} {p}: {e.strerror or e}") from None
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise ValueError(f"cannot read {what} {p}: not a UTF-8 text file (undecodable byte at offset {e.start})") from None
    if "\0" in text:
        raise ValueError(f"cannot read {what} {p}: not a text file (it contains NUL bytes)")
    return text


def read_toml(path: str | os.PathLike, what: str = "file") -> dict:
    """A TOML file's tables, read through :func:`read_text`; a syntax error names the file."""
    import tomllib

    try:
        return tomllib.loads(read_text(path, what))
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{path}: not valid TOML: {e}") from None
