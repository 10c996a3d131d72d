"""Policy shared by every parameter operation (pull, read, set, push, rollback, reboot): timeouts, attempts and
windows in :class:`ProtocolOptions`, interruption through ``ProtocolOptions.cancel`` (:class:`Interrupted`),
and the lost-link check every wait makes."""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable

from tricopter_gcs.errors import LinkError

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from tricopter_gcs.link.protocol import MavLink

__all__ = ["ProtocolOptions", "DEFAULT_OPTIONS", "Interrupted", "Progress", "check_cancel", "check_link"]

Progress = Callable[[str, int, int], None]  # (phase, done, total)


@dataclass(frozen=True)
class ProtocolOptions:
    """Timing and retry policy.

    Per-request timeouts come from the link's measured round trip and the number of requests in flight adapts
    between 1 and ``window`` (:mod:`tricopter_gcs.link.request_window`), so a link that queues (a narrow radio)
    is not flooded with retries."""

    window: int = 16  # most requests in flight
    timeout_s: float = 0.1  # first per-request timeout until round trips have been measured
    min_timeout_s: float = 0.03  # lower bound of the adaptive timeout
    backoff: float = 1.5
    max_timeout_s: float = 0.5  # cap of the grown timeout, unless 2 x the measured one is larger
    set_attempts: int = 8  # PARAM_SET attempts per parameter before the final verification read
    read_attempts: int = 10  # PARAM_REQUEST_READ attempts (by index or name) per parameter
    name_probe_attempts: int = 10  # reads of a name that may not exist (unknown names get no reply)
    rollback_attempts: int = 16
    list_idle_s: float = 0.3  # a list stream is over when nothing new came for this long
    list_first_timeout_s: float = 2.0  # no first PARAM_VALUE after a list request within this: resend
    list_requests: int = 3
    link_timeout_s: float = 5.0  # nothing at all from the vehicle for this long: link lost
    #: a rollback keeps trying this long without any message from the vehicle before it gives up (a link
    #: that was cut part-way through a push and comes back is rolled back)
    rollback_link_timeout_s: float = 30.0
    max_stages: int = 3  # re-list rounds for parameters that appear later
    reboot_timeout_s: float = 30.0
    #: after the last PARAM_SET of a push or a rollback, wait this long (at least 2 x the measured timeout:
    #: retries may still be queued on a slow link) for any delayed set still on its way, then read every
    #: touched parameter back once more
    settle_s: float = 0.3

    min_total_s: float = 1.5  # a request fails only after its attempts AND this long (a busy or starved host)
    #: name probes (names that may not exist get no reply at all): on a link that has lost nothing in the
    #: same window (every other name answered at its first request), a name is taken as absent after this many
    #: unanswered reads spanning max(quick_absent_s, 8 x round trip). Any late answer in the window turns this
    #: off and the full read_attempts / min_total_s apply, so that names a firmware lacks cost a few round
    #: trips on a clean link instead of the full retry budget.
    quick_absent_attempts: int = 3
    quick_absent_s: float = 0.15
    #: called often by every wait of the protocol: the interruptions so far (a sequence of reasons, e.g.
    #: ("SIGINT",)); a non-empty one raises :class:`Interrupted` there (the CLI's signal handlers fill it). A
    #: push interrupted after its first set rolls back, and only a further interruption stops that rollback
    cancel: Callable[[], Any] | None = field(default=None, compare=False)


DEFAULT_OPTIONS = ProtocolOptions()


class Interrupted(Exception):
    """``ProtocolOptions.cancel`` returned a reason (a signal): the protocol stopped sending."""

    def __init__(self, reason: Any) -> None:
        super().__init__(str(reason))
        self.reason = reason


def check_cancel(opts: ProtocolOptions) -> None:
    """Raise :class:`Interrupted` when ``opts.cancel`` reports an interruption."""
    if opts.cancel is not None:
        why = opts.cancel()
        if why:
            raise Interrupted(why[0] if isinstance(why, (tuple, list)) else why)


def check_link(link: MavLink, opts: ProtocolOptions, what: str) -> None:
    """:func:`check_cancel`, then LinkError when nothing came from the vehicle for ``opts.link_timeout_s``."""
    check_cancel(opts)
    idle = time.monotonic() - link.last_rx_s
    if idle > opts.link_timeout_s:
        raise LinkError(f"{link.url}: link lost during {what}: nothing from vehicle {link.target_system} "
                        f"for {idle:.1f} s")
