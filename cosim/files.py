"""Zip files (FMUs, SSP packages) extracted and read once per process.

Extracting the four FMUs of the vehicle and parsing and validating their
model descriptions and the SSP file's system structure cost more than
instantiating and initialising them; a process that runs a system again (the
next scenario, a benchmark's repeats, a sweep's points in one worker) would
redo all of it for the same files.  So each file is extracted once, into a
folder of the process's own temporary folder (an FMU without the binaries
of other platforms), and each reader reads it once: :func:`read_once` the file itself (the system structure),
:meth:`Extraction.read` the extracted files (the model description).
:func:`extract` reads the zip's central directory once, for the key and
the extraction.

What identifies a file is :func:`file_key`: its real path, device and inode,
size, modification and change times (in ns), and the name, CRC-32, sizes and
offset of every member the zip's central directory lists.  A file changed in
any way a caller could notice changes its key (a new member content changes
its CRC-32 and, but for a rewrite within one tick of the file system's clock
keeping the size, the times), and a changed file is extracted and read
afresh: an extraction or a reading is never served for a file that is no
longer the one it came from.

An extraction is shared: every :func:`extract` of the same file in the
process gets the same folder, read-only by convention (copy it to change
anything in it).  :meth:`Extraction.close` hands it back; the process keeps
up to :data:`KEPT` extractions nobody holds for the next use (the least
recently used go first), and its temporary folder, with everything in it,
is removed when the process exits.  A forked child starts with an empty
cache of its own (its parent owns the folder).
"""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
import zipfile
from collections import OrderedDict
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator, TypeVar

from fmpy import platform, platform_tuple

__all__ = ["Extraction", "KEPT", "PLATFORMS", "PREFIX", "READINGS", "extract", "file_key", "in_use", "read_once"]

KEPT = 16
"""How many extractions nobody holds the process keeps for their next use."""
READINGS = 64
"""How many readings (:func:`read_once`) the process keeps."""
PREFIX = "cosim_files_"
"""The name of the process's temporary folder begins so (the rest is tempfile's)."""

PLATFORMS = (platform, platform_tuple)
"""The folders of ``binaries/`` an extraction holds: this platform's, in FMI 2.0 and FMI 3.0 (fmpy's names)."""

T = TypeVar("T")


def file_key(path) -> tuple:
    """What identifies the content of the zip file at ``path`` (see the module docstring).

    Raises OSError if there is no such file, zipfile.BadZipFile if it is not a zip file.
    """
    with _opened(path) as (key, _):
        return key


@contextmanager
def _opened(path) -> Iterator[tuple[tuple, zipfile.ZipFile]]:
    """The :func:`file_key` of the zip file at ``path`` and the file open as a ZipFile (its directory read once)."""
    real = os.path.realpath(path)
    with open(real, "rb") as file:
        status = os.fstat(file.fileno())
        with zipfile.ZipFile(file) as package:
            members = tuple((m.filename, m.CRC, m.file_size, m.compress_size, m.header_offset)
                            for m in package.infolist())
            yield (real, status.st_dev, status.st_ino, status.st_size, status.st_mtime_ns, status.st_ctime_ns,
                   members), package


class _Cache:
    """The process's extractions and readings (a forked child makes its own)."""

    def __init__(self):
        self.pid = os.getpid()
        self.folder: str | None = None
        self.extractions: OrderedDict[tuple, _Folder] = OrderedDict()  # least recently used first
        self.readings: OrderedDict[tuple, object] = OrderedDict()

    def root(self) -> str:
        """The process's temporary folder, made on first use and removed at exit."""
        if self.folder is None:
            self.folder = tempfile.mkdtemp(prefix=PREFIX)
            atexit.register(self.remove, self.folder)
        return self.folder

    def remove(self, folder: str) -> None:
        if os.getpid() == self.pid:  # not in a forked child: the folder is its parent's
            shutil.rmtree(folder, ignore_errors=True)

    def trim(self) -> None:
        """Remove the least recently used extractions nobody holds beyond :data:`KEPT`."""
        idle = [key for key, held in self.extractions.items() if not held.users]
        for key in idle[:max(0, len(idle) - KEPT)]:
            shutil.rmtree(self.extractions.pop(key).folder, ignore_errors=True)


_cache = _Cache()
os.register_at_fork(after_in_child=lambda: globals().update(_cache=_Cache()))


class _Folder:
    """A file's extraction in the process's folder and how many :class:`Extraction` hold it."""

    def __init__(self, folder: str):
        self.folder = folder
        self.users = 0


class Extraction:
    """A zip file extracted for the process: its files are under :attr:`folder`.  Use as a context manager."""

    def __init__(self, key: tuple, held: _Folder):
        self._key = key
        self._held: _Folder | None = held
        held.users += 1
        self.folder = held.folder
        """The extracted files (shared with every other holder: read them, do not change them)."""

    def read(self, reader: Callable[[str], T]) -> T:
        """``reader(folder)`` of the extracted files (:attr:`folder`), read once per file content and reader.

        The key is the one :func:`extract` found (no second look at the
        file); the result is shared as :func:`read_once`'s is.
        """
        return _read((self._key, "extracted"), reader, self.folder)

    def close(self) -> None:
        """Hand the extraction back (the process keeps it for the next :func:`extract` of the file)."""
        held, self._held = self._held, None
        if held is not None:
            held.users -= 1
            _cache.trim()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def extract(path) -> Extraction:
    """The extraction of the zip file at ``path``, made on the first call for the file as it is now.

    Hand it back with :meth:`Extraction.close` (or use it as a context manager).
    """
    with _opened(path) as (key, package):
        held = _cache.extractions.get(key)
        if held is not None and not os.path.isdir(held.folder):  # removed by someone else
            del _cache.extractions[key]
            held = None
        if held is None:
            folder = tempfile.mkdtemp(prefix=f"{Path(key[0]).stem}_", dir=_cache.root())
            try:
                _unpack(package, folder)
            except BaseException:
                shutil.rmtree(folder, ignore_errors=True)
                raise
            held = _cache.extractions[key] = _Folder(folder)
    _cache.extractions.move_to_end(key)
    return Extraction(key, held)


def _unpack(package: zipfile.ZipFile, folder: str) -> None:
    """Extract ``package`` into ``folder``, but the binaries of other platforms (of an FMU).

    A member whose path has a backslash, a drive or device letter, a
    leading slash (fmpy's ``extract`` refuses these) or a ``..`` part
    (zipfile's ``extractall`` would drop it) is refused, before anything is
    written.  Of ``binaries/`` only this platform's folder is extracted
    (:data:`PLATFORMS`): the only one an importer here loads.  Each member
    is read whole, in one inflation (``extractall`` inflates 64 KiB at a
    time and copies the rest of the input at each).
    """
    members = package.infolist()
    for member in members:
        name = member.filename
        if "\\" in name or ":" in name or name.startswith("/") or ".." in name.split("/"):
            raise ValueError(f"illegal path {name} in {package.filename}: a member's path must use forward slashes "
                             "and must not contain a drive or device letter, begin with a slash or go up (..)")
    made = set()
    for member in members:
        if not _for_this_platform(member.filename):
            continue
        target = os.path.join(folder, *member.filename.split("/"))
        if member.is_dir():
            os.makedirs(target, exist_ok=True)
            continue
        parent = os.path.dirname(target)
        if parent not in made:
            os.makedirs(parent, exist_ok=True)
            made.add(parent)
        with open(target, "wb") as file:
            file.write(package.read(member))


def _for_this_platform(name: str) -> bool:
    """False for a member in the folder of another platform than :data:`PLATFORMS` in ``binaries/``."""
    top, _, rest = name.partition("/")
    return top != "binaries" or "/" not in rest or rest.partition("/")[0] in PLATFORMS


def read_once(path, reader: Callable[[str], T]) -> T:
    """``reader(path)`` (a path as str), read on the first call for the file as it is now and reader.

    The result is shared by every caller: readers whose results nobody
    changes only (fmpy's model description, the SSP system structure).
    """
    key = file_key(path)
    return _read(key, reader, key[0])


def _read(file: tuple, reader: Callable[[str], T], argument: str) -> T:
    """``reader(argument)``, read once for the key ``file`` (a :func:`file_key`, or one with what is read)."""
    key = (file, reader)
    if key in _cache.readings:
        _cache.readings.move_to_end(key)
        return _cache.readings[key]  # type: ignore[return-value]
    found = reader(argument)
    _cache.readings[key] = found
    while len(_cache.readings) > READINGS:
        _cache.readings.popitem(last=False)
    return found


def in_use() -> list[str]:
    """The folders of the extractions held now (an :class:`Extraction` not closed), sorted."""
    return sorted(held.folder for held in _cache.extractions.values() if held.users)
