"""How many requests a link carries at once and how long to wait for each: measured, not assumed.

:class:`LinkTiming` is kept per link (``link.timing``) across the phases of a push (plan reads, sets, read-back,
rollback), so that a later phase starts from what the earlier ones measured.

* Round trip (RFC 6298, TCP's retransmission timer): the first sample R gives ``srtt = R``, ``rttvar = R/2``;
  later ones ``rttvar = 3/4 rttvar + 1/4 |srtt - R|``, ``srtt = 7/8 srtt + 1/8 R``. Only answers to a request
  sent once are samples (Karn's rule: an answer after a resend cannot be told apart), except before the first
  one: then the time since the request was first sent is taken (an upper bound: the first answer to anything
  comes a round trip after its first send at the earliest, later samples correct it). Without that, a link
  whose round trip is longer than the first timeouts would answer only resent requests and never be measured.
* Timeout of a request: ``srtt + max(10 ms, 4 rttvar)`` (at least ``min_timeout_s``; ``timeout_s`` before the
  first sample), times ``backoff ** attempt`` for its own resends, times the link's ``backoff`` factor. The
  factor doubles on a timeout (at most once per round trip) and is reset by the next clean sample: a link whose
  queue is longer than the current timeout answers only resent requests (no samples), and without the factor
  the timeout would never grow past the queue. Once a round trip was measured the product is capped at
  ``max(max_timeout_s, 2 x the first attempt's)``: a cut link is still probed every second or so, so that it
  is noticed soon after it comes back, and a request that is never answered fails within seconds.
* Requests in flight (AIMD, TCP Reno's congestion window): starts at the limit, ``+1`` per answer below
  ``ssthresh`` and ``+1/cwnd`` above it; a timeout with no answer at all meanwhile halves it (at most once per
  round trip, a burst of timeouts is one congestion event) down to 1. A timeout while later requests were
  answered is a dropped datagram, not congestion: resent, window kept. A narrow link (a radio at 30 packets/s) then carries about what it can
  pass instead of a queue of resends of resends.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["LinkTiming", "link_timing", "MAX_LINK_BACKOFF", "MAX_FIRST_BACKOFF"]

#: the largest factor timeouts on a link grow by without a clean sample
MAX_LINK_BACKOFF = 4.0
#: the same before the first round trip was measured (a first timeout of 0.1 s grows to 6.4 s)
MAX_FIRST_BACKOFF = 64.0
MAX_FIRST_TIMEOUT_S = 5.0


@dataclass
class LinkTiming:
    """Round-trip estimate and request window of one link (see the module docstring)."""

    srtt: float | None = None
    rttvar: float = 0.0
    backoff: float = 1.0
    cwnd: float | None = None
    ssthresh: float = 1e9
    last_cut_s: float = -1e9
    samples: int = 0
    timeouts: int = 0
    min_window: float = 1e9  # the smallest the window got (reported by benchmarks)
    max_srtt: float = 0.0

    def sample(self, r: float) -> None:
        """An answer ``r`` seconds after its one request."""
        if self.srtt is None:
            self.srtt, self.rttvar = r, r / 2
        else:
            self.rttvar = 0.75 * self.rttvar + 0.25 * abs(self.srtt - r)
            self.srtt = 0.875 * self.srtt + 0.125 * r
        self.max_srtt = max(self.max_srtt, self.srtt)
        self.samples += 1
        self.backoff = 1.0

    def base_timeout(self, opts: Any) -> float:
        """The first attempt's timeout from the measurements alone (no backoff)."""
        if self.srtt is None:
            return opts.timeout_s
        return max(opts.min_timeout_s, self.srtt + max(0.01, 4 * self.rttvar))

    def timeout(self, opts: Any, attempt: int) -> float:
        """Timeout of attempt ``attempt`` (0-based) of a request."""
        base = self.base_timeout(opts)
        t = base * opts.backoff ** max(0, attempt) * self.backoff
        if self.srtt is None:  # grows until the first answer (a round trip longer than 5 s is no link)
            return min(MAX_FIRST_TIMEOUT_S, t)
        return min(max(opts.max_timeout_s, 2 * base), t)

    def on_answer(self, limit: int) -> None:
        c = self.cwnd if self.cwnd is not None else float(limit)
        c += 1.0 if c < self.ssthresh else 1.0 / c
        self.cwnd = min(float(limit), c)

    def on_timeout(self, now: float, opts: Any, limit: int, silent: bool = True, first: bool = True) -> None:
        """A request timed out. ``silent``: nothing at all was answered meanwhile (congestion, a stall or a
        cut: the window halves, timeouts grow); else a request sent after it was answered, so it was dropped
        on a link that is otherwise flowing (resent at once, window and timeouts kept: on a lossy radio
        halving per loss would make a 30 %-loss push crawl at one request in flight). Only a request's
        ``first`` timeout is a congestion event: a name that never answers (absent) halves the window once,
        not down to 1 and for ever."""
        self.timeouts += 1
        c = self.cwnd if self.cwnd is not None else float(limit)
        if silent and first and now - self.last_cut_s >= self.timeout(opts, 0):  # one cut per round trip (a burst is one event)
            self.last_cut_s = now
            self.ssthresh = max(2.0, c / 2)
            self.cwnd = max(1.0, c / 2)
            # before the first sample the round trip is unknown: grow until one request is answered unresent
            cap = MAX_LINK_BACKOFF if self.srtt is not None else MAX_FIRST_BACKOFF
            self.backoff = min(self.backoff * 2.0, cap)
        self.min_window = min(self.min_window, self.cwnd if self.cwnd is not None else c)

    def window(self, limit: int) -> int:
        c = self.cwnd if self.cwnd is not None else float(limit)
        return max(1, min(limit, int(c)))

    def settle_s(self, opts: Any) -> float:
        """How long a delayed (queued or resent) request may still be on its way: at least ``opts.settle_s``,
        else twice the largest first-attempt timeout measured (a queue drains within it)."""
        worst = self.base_timeout(opts)
        if self.srtt is not None:
            worst = max(worst, self.max_srtt + max(0.01, 4 * self.rttvar))
        return max(opts.settle_s, 2 * min(worst, opts.max_timeout_s))

    def to_dict(self) -> dict:
        return {"srtt_s": None if self.srtt is None else round(self.srtt, 4), "rttvar_s": round(self.rttvar, 4),
                "window": None if self.cwnd is None else round(self.cwnd, 2),
                "min_window": None if self.min_window > 1e8 else round(self.min_window, 2),
                "samples": self.samples, "timeouts": self.timeouts}


def link_timing(link: Any) -> LinkTiming:
    """The :class:`LinkTiming` of ``link`` (created on first use)."""
    t = getattr(link, "timing", None)
    if not isinstance(t, LinkTiming):
        t = LinkTiming()
        try:
            link.timing = t
        except AttributeError:
            pass
    return t
