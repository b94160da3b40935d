"""Writes that fail as on a full disk, for the tests of issue 27 item 3.

* :func:`file_size_limit`: a ``preexec_fn`` that caps every file the process writes
  (RLIMIT_FSIZE, SIGXFSZ ignored): a write past the cap fails with EFBIG, through the
  same paths as ENOSPC (Python's write, HDF5's); no privileges needed.
* :func:`on_small_tmpfs`: the command run inside a new mount namespace with a tmpfs of
  a given size at a folder (ENOSPC, a real full disk; ``unshare``, as root or through a
  user namespace), then the folder listed and the checkpoint's step read there, since
  the tmpfs goes with the namespace;
* :func:`on_read_only_bind`: the command with a folder bind-mounted read-only on another
  (a read-only mount point), in a mount namespace of its own as well.
"""

from __future__ import annotations

import resource
import shutil
import signal
import subprocess
import sys


def file_size_limit(nbytes: int):
    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (nbytes, nbytes))

    return limit


_CHECK = (
    "import sys; from workflows.run.checkpoint import read_checkpoint as r; "
    "print('checkpoint step', r(sys.argv[1]).step)"
)


def can_mount_tmpfs(folder) -> bool:
    if shutil.which("unshare") is None:
        return False
    script = 'mount -t tmpfs -o size=64k tmpfs "$1"'
    cmd = ["unshare", "--mount", "--map-root-user", "sh", "-c", script, "sh", str(folder)]
    return subprocess.run(cmd, capture_output=True).returncode == 0


def on_small_tmpfs(cmd, folder, size: str, checkpoint) -> list[str]:
    """``cmd`` with a tmpfs of ``size`` at ``folder``; prints ``rc N``, the folder's
    entries (``ls -A``) and ``checkpoint step K`` of ``checkpoint`` (if it reads)."""
    script = (
        'mount -t tmpfs -o size="$1" tmpfs "$2" || exit 99; d="$2"; c="$3"; shift 3; '
        '"$@"; echo "rc $?"; ls -A "$d"; ' + f'"{sys.executable}" -c "{_CHECK}" "$c" || true'
    )
    return ["unshare", "--mount", "--map-root-user", "sh", "-c", script, "sh", size,
            str(folder), str(checkpoint), *cmd]  # fmt: skip


def on_read_only_bind(cmd, source, target) -> list[str]:
    """``cmd`` with ``source`` bind-mounted read-only at ``target``."""
    script = (
        'mount --bind "$1" "$2" && mount -o remount,bind,ro "$2" || exit 99; shift 2; exec "$@"'
    )
    return ["unshare", "--mount", "--map-root-user", "sh", "-c", script, "sh", str(source),
            str(target), *cmd]  # fmt: skip
