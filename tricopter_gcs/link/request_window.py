"""Parameter requests in a sliding window (:class:`RequestWindow`), and how many requests a link carries at once
and how long to wait for each (:class:`LinkTiming`): measured, not assumed.

:class:`RequestWindow` sends requests (reads or sets) with per-request timeouts and a bounded number of attempts,
matches the answers (PARAM_VALUE, or STATUSTEXT ``[pm] unknown param: NAME``) and fails what stays unanswered;
every wait checks ``ProtocolOptions.cancel`` and the lost-link deadline.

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
  answered is a dropped datagram, not congestion: resent, window kept. A narrow link (a radio at 30
  packets/s) then carries about what it can pass instead of a queue of resends of resends.
"""
from __future__ import annotations

import re
import time
from dataclasses import dataclass
from typing import Any, Callable, Hashable, Iterable

from tricopter_gcs.link.param_options import Progress, ProtocolOptions, check_cancel, check_link

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from tricopter_gcs.link.protocol import MavLink

__all__ = ["LinkTiming", "link_timing", "RequestWindow", "MAX_LINK_BACKOFF", "MAX_FIRST_BACKOFF"]

#: first-request answers a window needs before silence may be taken for absence (the quick verdict on names a
#: vehicle lacks): a link that loses 30 % each way answers a first request about half the time, so a couple of
#: lucky answers beside a real name whose answers were all lost made it "not on the vehicle" (1 push in about
#: 25 in tests/link/test_mutants_push.py under load); ten in a row on such a link: 1 in 1300, and then the
#: quick attempts must all be lost too
MIN_CLEAN_ANSWERS = 10
#: the largest factor timeouts on a link grow by without a clean sample
MAX_LINK_BACKOFF = 4.0
#: the same before the first round trip was measured (a first timeout of 0.1 s grows to 6.4 s)
MAX_FIRST_BACKOFF = 64.0
MAX_FIRST_TIMEOUT_S = 5.0
_UNKNOWN_RE = re.compile(r"\[pm\] unknown param: (\S+)")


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


def link_timing(link: MavLink) -> LinkTiming:
    """The :class:`LinkTiming` of ``link`` (created on first use)."""
    t = getattr(link, "timing", None)
    if not isinstance(t, LinkTiming):
        t = LinkTiming()
        try:
            link.timing = t
        except AttributeError:
            pass
    return t


@dataclass
class _Req:
    key: Hashable
    attempts: int = 0
    deadline: float = 0.0
    sent_s: float = 0.0
    first_s: float = 0.0
    seq: int = -1  # order of its latest send among all sends of the window
    unmeasured: bool = False  # first sent while the link's round trip was still unknown
    overtaken: bool = False  # resent because a request sent after it was answered first: it was lost


class RequestWindow:
    """Sliding-window request engine (see the module docstring): ``send(key, attempt)`` sends; ``match(msg) ->
    key|None`` recognises an answer (and may store it); keys that PX4's STATUSTEXT ``[pm] unknown param: NAME``
    names (through ``unknown_key``) fail at once. After :meth:`run`: ``done``, ``failed``, ``unknown``, ``sent``,
    ``n_sent``, ``n_retries`` and :attr:`clean`."""

    def __init__(self, link: MavLink, keys: Iterable[Hashable], send: Callable[[Hashable, int], None],
                 match: Callable[[Any], Hashable | None], attempts: int, opts: ProtocolOptions, what: str,
                 progress: Progress | None = None, stop_on_failure: bool = False,
                 unknown_key: Callable[[str], Hashable | None] | None = None, quick_absent: bool = False,
                 known_clean: bool = False) -> None:
        self.link, self.send, self.match = link, send, match
        self.attempts, self.opts, self.what = attempts, opts, what
        self.pending = list(keys)
        self.total = len(self.pending)
        self.progress = progress
        self.stop_on_failure = stop_on_failure
        self.unknown_key = unknown_key
        self.done: list[Hashable] = []
        self.failed: list[Hashable] = []
        self.unknown: list[Hashable] = []
        self.sent: set[Hashable] = set()
        self.n_sent = 0
        self.n_retries = 0
        self.quick_absent = quick_absent
        self.known_clean = known_clean  # the caller saw this link lose nothing just before
        self.late_answers = 0  # answers that needed more than one request: the link loses or delays
        self._seq = 0

    @property
    def clean(self) -> bool:
        """Every answered key answered its first request, and enough of them did to tell a clean link from a
        lossy one (:data:`MIN_CLEAN_ANSWERS`), or the caller knows the link lost nothing just before."""
        return (len(self.done) >= MIN_CLEAN_ANSWERS or self.known_clean) and self.late_answers == 0

    def run(self) -> "RequestWindow":
        inflight: dict[Hashable, _Req] = {}
        pending = list(reversed(self.pending))
        aborted = False
        timing = link_timing(self.link)
        limit = self.opts.window
        # A request whose timeout has passed counts as lost only when a request sent after it was answered (the
        # vehicle answers in order: it was dropped), or when nothing at all was answered for a first-attempt
        # timeout. While answers keep coming the link is queueing, not losing (a narrow radio): resending then
        # only lengthens the queue (RFC 6298 5.3 restarts its timer on every new acknowledgement likewise).
        self._last_answer_s = time.monotonic()
        self._answered_seq = -1

        def lost(r: _Req, now: float) -> bool:
            return r.deadline <= now and (self._answered_seq > r.seq or
                                          now - self._last_answer_s >= timing.timeout(self.opts, 0))

        def due(r: _Req) -> float:
            if self._answered_seq > r.seq:
                return r.deadline
            return max(r.deadline, self._last_answer_s + timing.timeout(self.opts, 0))

        while pending and not aborted or inflight:
            check_cancel(self.opts)
            now = time.monotonic()
            while pending and not aborted and len(inflight) < timing.window(limit):
                r = _Req(pending.pop())
                self._send(r, now)
                inflight[r.key] = r
            wait = min(due(r) for r in inflight.values()) - time.monotonic() if inflight else 0.0
            m = self.link.recv(types=("PARAM_VALUE", "STATUSTEXT"), timeout_s=max(0.0, min(wait, 0.05)))
            if m is not None and m.get_srcComponent() != self.link.target_component:
                m = None  # another component of the vehicle (camera, gimbal): not an answer to us
            if m is not None:
                if m.get_type() == "STATUSTEXT":
                    text = m.text if isinstance(m.text, str) else m.text.decode("ascii", "replace")
                    mm = _UNKNOWN_RE.search(text)
                    if mm and self.unknown_key is not None:
                        k = self.unknown_key(mm.group(1))
                        if k in inflight:
                            self._answered(inflight.pop(k))
                            self.unknown.append(k)
                            self._tick()
                else:
                    k = self.match(m)
                    if k is not None and k in inflight:
                        r = inflight.pop(k)
                        self._answered(r)
                        if r.attempts == 1:  # unambiguous sample (Karn)
                            timing.sample(time.monotonic() - r.sent_s)
                            self.link.rtt_s = timing.srtt
                        elif timing.srtt is None:  # the first measurement: since the first send (upper bound)
                            timing.sample(time.monotonic() - r.first_s)
                            self.link.rtt_s = timing.srtt
                        elif not r.unmeasured or r.overtaken:
                            # a resend on a guessed timeout (no round trip known yet) is no loss; one after
                            # a later request was answered first is, measured or not
                            self.late_answers += 1
                        timing.on_answer(limit)
                        self.done.append(k)
                        self._tick()
            now = time.monotonic()
            quick_s = None
            # decided only at the end of the window: every other name answered at its first request, and all
            # that is left are names unanswered after their quick attempts (a lossy link shows late answers first)
            if self.quick_absent and self.clean and not pending and all(
                    r.attempts >= self.opts.quick_absent_attempts for r in inflight.values()):
                quick_s = max(self.opts.quick_absent_s, 8 * (getattr(self.link, "rtt_s", None) or 0.0))
            # a slow link is not a failed one: a request fails only once it has been tried for 10 first-attempt
            # timeouts (the measured round trip) as well as min_total_s
            fail_after_s = max(self.opts.min_total_s, 10 * timing.base_timeout(self.opts))
            for k, r in list(inflight.items()):
                if lost(r, now):
                    quick_fail = (quick_s is not None and r.attempts >= self.opts.quick_absent_attempts
                                  and now - r.first_s >= quick_s)
                    if quick_fail or (r.attempts >= self.attempts and now - r.first_s >= fail_after_s):
                        del inflight[k]
                        self.failed.append(k)
                        self._tick()
                        if self.stop_on_failure:
                            aborted = True
                    else:
                        self.n_retries += 1
                        r.overtaken = r.overtaken or self._answered_seq > r.seq
                        timing.on_timeout(now, self.opts, limit, silent=self._answered_seq <= r.seq,
                                          first=r.attempts == 1)
                        self._send(r, now)
            check_link(self.link, self.opts, self.what)
        return self

    def _answered(self, r: _Req) -> None:
        self._last_answer_s = time.monotonic()
        self._answered_seq = max(self._answered_seq, r.seq)

    def _send(self, r: _Req, now: float) -> None:
        self._seq += 1
        r.seq = self._seq
        self.send(r.key, r.attempts)
        self.sent.add(r.key)
        self.n_sent += 1
        r.deadline = now + link_timing(self.link).timeout(self.opts, r.attempts)
        r.sent_s = now
        if r.attempts == 0:
            r.first_s = now
            r.unmeasured = link_timing(self.link).srtt is None
        r.attempts += 1

    def _tick(self) -> None:
        if self.progress is not None:
            self.progress(self.what, len(self.done) + len(self.failed) + len(self.unknown), self.total)
