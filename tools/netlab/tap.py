"""TAP devices inside named network namespaces, opened by one process (the relay).

``ip netns add`` names live in /run/netns; ``setns(2)`` (through libc: Python 3.11 has no
``os.setns``) moves the calling thread into one just long enough to attach to its TAP device by
name, and back. The file descriptor keeps working from any namespace.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import fcntl
import os
import struct

NETNS_DIR = "/run/netns"
CLONE_NEWNET = 0x40000000
TUNSETIFF = 0x400454CA
IFF_TAP, IFF_NO_PI = 0x0002, 0x1000


def _setns(fd: int) -> None:
    libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
    if libc.setns(fd, CLONE_NEWNET) != 0:
        err = ctypes.get_errno()
        raise OSError(err, f"setns: {os.strerror(err)}")


def open_tap(netns: str, device: str) -> int:
    """A non-blocking fd of the TAP ``device`` (created with ``ip tuntap add``) in ``netns``."""
    own = os.open("/proc/self/ns/net", os.O_RDONLY)
    target = os.open(os.path.join(NETNS_DIR, netns), os.O_RDONLY)
    try:
        _setns(target)
        try:
            fd = os.open("/dev/net/tun", os.O_RDWR | os.O_NONBLOCK)
            ifr = struct.pack("16sH", device.encode(), IFF_TAP | IFF_NO_PI)
            try:
                fcntl.ioctl(fd, TUNSETIFF, ifr)
            except OSError:
                os.close(fd)
                raise
        finally:
            _setns(own)
    finally:
        os.close(own)
        os.close(target)
    return fd
