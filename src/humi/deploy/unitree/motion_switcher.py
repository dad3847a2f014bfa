"""Releasing Unitree's own locomotion before low-level control: the motion-switcher RPC.

On a real G1, Unitree's controller owns the motors until its mode is released; low-level
commands are ignored until then. The request goes out on
``rt/api/motion_switcher/request`` as a ``unitree_api`` :class:`Request` (header: an id
unique to the call, the API id, lease 0, priority 0, a reply wanted; parameter ``"{}"``)
and the answer comes back on ``.../response`` with the same id. API ids as in Unitree's
SDK: 1001 check mode (the answer's ``data`` is JSON with the mode's ``name``, empty once
released), 1003 release mode.

Unitree's MuJoCo simulator has no motion switcher: nothing answers. A call that gets no
answer within its timeout raises :class:`NoMotionSwitcherError` with one line; against the
simulator, ``humi deploy lowlevel --unitree-sim`` skips the release.
"""

from __future__ import annotations

import json
import threading
import time

from humi.deploy.unitree import channel
from humi.deploy.unitree.messages import Request, Response
from humi.errors import InputError

SERVICE = "motion_switcher"
CHECK_MODE = 1001
RELEASE_MODE = 1003


class NoMotionSwitcherError(InputError):
    """Nothing answered the motion-switcher RPC."""


class MotionSwitcher:
    """A client of the G1's motion switcher."""

    retry_s = 0.5

    def __init__(self, dp, timeout_s: float = 3.0) -> None:
        self.timeout_s = timeout_s
        self._writer = channel.writer(dp, f"rt/api/{SERVICE}/request", Request)
        self._replies: dict[int, Response] = {}
        self._cond = threading.Condition()
        self._reader = channel.listening_reader(dp, f"rt/api/{SERVICE}/response", Response,
                                                self._on_reply)

    def _on_reply(self, reader) -> None:
        for reply in reader.take(8):
            if isinstance(reply, Response):
                with self._cond:
                    self._replies[reply.header.identity.id] = reply
                    self._cond.notify_all()

    def call(self, api_id: int) -> tuple[int, str]:
        """The answer's status code and data; :class:`NoMotionSwitcherError` without one.

        DDS finds the other side some time after the writer is made, and a request sent
        before that is lost: the request goes out once the writer has matched a reader, and
        again every :attr:`retry_s` until an answer comes or the timeout passes (check and
        release are idempotent)."""
        request = Request(parameter=json.dumps({}))
        call_id = time.monotonic_ns()
        request.header.identity.id, request.header.identity.api_id = call_id, api_id
        deadline = time.monotonic() + self.timeout_s
        sent_at = None
        with self._cond:
            while call_id not in self._replies:
                now = time.monotonic()
                if (sent_at is None or now - sent_at > self.retry_s) and \
                        self._writer.get_matched_subscriptions():
                    self._writer.write(request)
                    sent_at = now
                left = deadline - now
                if left <= 0:
                    raise NoMotionSwitcherError(
                        f"no answer from the G1's motion switcher in {self.timeout_s:g} s "
                        "(is the robot on this network interface and switched on? Against "
                        "Unitree's MuJoCo simulator, which has none, pass --unitree-sim)")
                self._cond.wait(min(left, 0.05))
            reply = self._replies.pop(call_id)
        return reply.header.status.code, reply.data

    def current_mode(self) -> str:
        """The name of the mode that owns the motors ("" once released)."""
        code, data = self.call(CHECK_MODE)
        if code != 0:
            raise InputError(f"the G1's motion switcher refused check mode (code {code})")
        try:
            return str(json.loads(data).get("name", "")) if data else ""
        except (ValueError, AttributeError):
            raise InputError(f"the G1's motion switcher answered {data[:80]!r}, not JSON "
                             "with a mode name") from None

    def release(self, attempts: int = 20, pause_s: float = 0.5) -> None:
        """Release whatever mode owns the motors, as Unitree's low-level example does."""
        for _ in range(attempts):
            if not self.current_mode():
                return
            self.call(RELEASE_MODE)
            time.sleep(pause_s)
        raise InputError("Unitree's motion mode did not release; stop it from the app")
