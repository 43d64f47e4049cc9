"""PyBullet clients, made quietly.

Every client symplan opens comes from ``connect``: the C library prints ``argv[0]=`` to file
descriptor 1 when a client connects, past ``sys.stdout``, and that line would corrupt the output
of commands that print a plan or JSON.
"""

from __future__ import annotations

import os
import sys

import pybullet as pb
from pybullet_utils.bullet_client import BulletClient


def connect(gui: bool = False) -> BulletClient:
    """A new PyBullet client, without the ``argv[0]=`` line the C library prints on connect.

    That line goes to file descriptor 1 from C, past ``sys.stdout``, and would corrupt the output
    of commands that print a plan or JSON; so fd 1 points at /dev/null for the call.
    """
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 1)
            try:
                return BulletClient(connection_mode=pb.GUI if gui else pb.DIRECT)
            finally:
                os.dup2(saved, 1)
    finally:
        os.close(saved)
