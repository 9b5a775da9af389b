"""What both transports share: user callbacks that raise are counted and logged once, never fatal."""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

log = logging.getLogger("distpatrol.transport")


class GuardedCallbacks:
    """Base of the transports: runs subscriber callbacks and queryable handlers under a guard.

    An exception from user code is counted in `handler_errors`; the first one is logged with its
    traceback, and the receiver goes on.
    """

    def __init__(self):
        self.handler_errors = 0
        """Exceptions raised by this transport's callbacks and handlers."""
        self._errors_lock = threading.Lock()

    def _guarded(self, fn: Callable[..., Any], *args) -> tuple[bool, Any]:
        """(True, fn(*args)), or (False, None) after counting the exception it raised."""
        try:
            return True, fn(*args)
        except Exception:
            with self._errors_lock:
                self.handler_errors += 1
                first = self.handler_errors == 1
            if first:
                log.exception("%s: a callback raised (counted in handler_errors, logged once)", type(self).__name__)
            return False, None


def reply_bytes(handler: Callable[[bytes], bytes], payload: bytes) -> bytes:
    """The handler's reply to `payload` as bytes; TypeError when it returns anything else."""
    reply = handler(payload)
    if not isinstance(reply, (bytes, bytearray, memoryview)):
        raise TypeError(f"a queryable handler must return bytes, got {type(reply).__name__}")
    return bytes(reply)
