"""The file under a bag's MCAP writer that keeps, in memory and in order, what a full disk
refuses, until the writer can write it (see :mod:`pfh_ros.bag.writer`)."""

from __future__ import annotations

import errno
from typing import IO

#: The errors that mean the disk (or the user's quota) has no room left.
FULL_DISK = (errno.ENOSPC, errno.EDQUOT)


class SpillStream:
    """The file under the MCAP writer: bytes written at once where the disk takes them; once
    it refuses them for want of space (``full``), these and all later ones are kept in memory,
    in order, until :meth:`drain` writes them. ``tell`` counts both, as the writer expects."""

    def __init__(self, raw: IO[bytes]):
        self.raw = raw
        self.pending = bytearray()
        self.position = 0
        self.full: OSError | None = None

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        done = 0
        if not self.pending:
            try:
                while done < len(view):
                    done += self.raw.write(view[done:])
            except OSError as error:
                if error.errno not in FULL_DISK:
                    raise
                self.full = error
        self.pending += view[done:]
        self.position += len(view)
        return len(view)

    def drain(self) -> None:
        """Write what was kept; OSError if the disk still refuses (what it took is gone from
        memory, the rest stays)."""
        while self.pending:
            written = self.raw.write(self.pending)
            del self.pending[:written]

    def tell(self) -> int:
        return self.position

    def flush(self) -> None:
        """Nothing is buffered here but what the disk refused."""

    def fileno(self) -> int:
        return self.raw.fileno()

    def close(self) -> None:
        self.raw.close()
