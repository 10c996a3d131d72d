"""MAVLink parameter protocol against PX4: pull every parameter, read some, and a verified, reversible push.

PX4's behaviour this module is built for (``docs/px4-facts.md`` A):

* values are bytewise (the INT32's 4 bytes in the float field), sent and compared as raw bytes
  (:class:`~tricopter_gcs.link.param_wire.ParamCodec`), so even signalling-NaN bit patterns survive;
* every accepted PARAM_SET produces two PARAM_VALUE messages (echo, then a duplicate 10-20 ms later): answers
  are matched by **name and value**, never "the next message";
* a PARAM_SET whose type differs from the parameter's is silently ignored: the type always comes from the
  vehicle (read first);
* an unknown name gets no PARAM_VALUE (a set: STATUSTEXT ``[pm] unknown param: NAME``; a read: nothing):
  bounded retries, then reported;
* parameters can appear after others change (``CA_ROTOR<i>_*`` after ``CA_ROTOR_COUNT``): the push re-lists and
  pushes the rest.

All requests go out in a sliding window with per-request timeouts that grow (backoff) and a bounded number
of attempts. Every wait has a deadline; nothing prints; results are dataclasses.
"""
from __future__ import annotations

import logging
import re
import struct
import time
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Hashable, Iterable, Mapping

from tricopter_gcs.errors import InputError, LinkError, VerificationError
from tricopter_gcs.link.param_wire import param_id_str, param_value_raw
from tricopter_gcs.link.request_window import LinkTiming, link_timing
from tricopter_gcs.px4.param_codec import decode_bits, encode_bits
from tricopter_gcs.px4.params import PX4Param, ParamSet, ParamType, UploadPlan, plan_upload

__all__ = [
    "ProtocolOptions",
    "PullReport",
    "PushReport",
    "RollbackReport",
    "VehicleArmedError",
    "UnknownNamesError",
    "Interrupted",
    "LinkTiming",  # re-exported: ``link.timing`` after a push (request_window.py)
    "pull",
    "read_params",
    "push",
    "reboot_and_wait",
    "vehicle_info",
    "VehicleInfo",
    "HASH_CHECK_NAME",
]

log = logging.getLogger(__name__)

HASH_CHECK_NAME = "_HASH_CHECK"
MAV_PARAM_TYPE_UINT32 = 5
MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN = 246
REBOOT_SILENCE_S = 0.3  # no message at all for this long after the ACK: the vehicle is rebooting
#: a rollback round that failed with nothing from the vehicle for this long is repeated (the link is down)
ROLLBACK_SILENT_S = 2.0
_UNKNOWN_RE = re.compile(r"\[pm\] unknown param: (\S+)")
_UNKNOWN_ID_RE = re.compile(r"\[pm\] unknown param ID: (-?\d+)")

Progress = Callable[[str, int, int], None]  # (phase, done, total)


class VehicleArmedError(InputError):
    """The vehicle is armed and the operation would change it (exit 2; use force to override)."""


class UnknownNamesError(VerificationError):
    """Names to push that are neither on the vehicle nor known parameters of its firmware (misspelt?): nothing
    was sent (exit 1)."""

    def __init__(self, names: Iterable[str]) -> None:
        self.names = tuple(names)
        shown = ", ".join(self.names[:20]) + (f" and {len(self.names) - 20} more" if len(self.names) > 20 else "")
        super().__init__(f"{len(self.names)} name(s) are neither on the vehicle nor known PX4 parameters: {shown}; "
                         "nothing sent (check the spelling, or use --skip-unknown to push the rest)")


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
    #: off and the full read_attempts / min_total_s apply. PX4 SITL lacks 13 names the generated file holds
    #: (PWM_MAIN_MIN/MAX/DIS, PWM_MAIN_TIM2): without this every push waited 2 x 1.5 s for them.
    quick_absent_attempts: int = 3
    quick_absent_s: float = 0.15
    #: called often by every wait of the protocol: the interruptions so far (a sequence of reasons, e.g.
    #: ("SIGINT",)); a non-empty one raises :class:`Interrupted` there (the CLI's signal handlers fill it). A
    #: push interrupted after its first set rolls back, and only a further interruption stops that rollback
    cancel: Callable[[], Any] | None = field(default=None, compare=False)


class Interrupted(Exception):
    """``ProtocolOptions.cancel`` returned a reason (a signal): the protocol stopped sending."""

    def __init__(self, reason: Any) -> None:
        super().__init__(str(reason))
        self.reason = reason


def _check_cancel(opts: "ProtocolOptions") -> None:
    if opts.cancel is not None:
        why = opts.cancel()
        if why:
            raise Interrupted(why[0] if isinstance(why, (tuple, list)) else why)


DEFAULT_OPTIONS = ProtocolOptions()


# --------------------------------------------------------------------------------------------------------
# message helpers


def _param_from_msg(m: Any) -> PX4Param | None:
    t = int(m.param_type)
    if t not in (6, 9):
        return None
    name = param_id_str(m)
    try:
        return PX4Param(name, decode_bits(param_value_raw(m), t), ParamType(t))
    except ValueError:
        return None


def _check_link(link: Any, opts: ProtocolOptions, what: str) -> None:
    _check_cancel(opts)
    idle = time.monotonic() - link.last_rx_s
    if idle > opts.link_timeout_s:
        raise LinkError(f"{link.url}: link lost during {what}: nothing from vehicle {link.target_system} "
                        f"for {idle:.1f} s")


@dataclass
class _Req:
    key: Hashable
    attempts: int = 0
    deadline: float = 0.0
    sent_s: float = 0.0
    first_s: float = 0.0
    seq: int = -1  # order of its latest send among all sends of the window
    unmeasured: bool = False  # first sent while the link's round trip was still unknown



class _Window:
    """Sliding-window request engine: ``send(key, attempt)`` sends; ``match(msg) -> key|None`` recognises an
    answer (and may store it); ``unknown`` keys reported by STATUSTEXT fail at once."""

    def __init__(self, link: Any, keys: Iterable[Hashable], send: Callable[[Hashable, int], None],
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
        self.statustexts: list[str] = []
        self.quick_absent = quick_absent
        self.known_clean = known_clean  # the caller saw this link lose nothing just before
        self.late_answers = 0  # answers that needed more than one request: the link loses or delays
        self._seq = 0

    @property
    def clean(self) -> bool:
        """Every answered key answered its first request (and something was answered)."""
        return (bool(self.done) or self.known_clean) and self.late_answers == 0

    def run(self) -> "_Window":
        inflight: dict[Hashable, _Req] = {}
        pending = list(reversed(self.pending))
        aborted = False
        timing = self.timing = link_timing(self.link)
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
            _check_cancel(self.opts)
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
                    self.statustexts.append(text)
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
                        elif not r.unmeasured:  # resent before any round trip was known: not a loss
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
                        timing.on_timeout(now, self.opts, limit, silent=self._answered_seq <= r.seq,
                                          first=r.attempts == 1)
                        self._send(r, now)
            _check_link(self.link, self.opts, self.what)
        if aborted:
            self.not_sent = list(reversed(pending))
        else:
            self.not_sent = []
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


# --------------------------------------------------------------------------------------------------------
# vehicle info


@dataclass(frozen=True)
class VehicleInfo:
    system_id: int
    component_id: int
    autopilot: int
    vehicle_type: int
    flight_sw_version: int | None
    capabilities: int | None

    @property
    def version_string(self) -> str | None:
        """PX4's ``1.16.0 official`` form of flight_sw_version (None when unknown)."""
        v = self.flight_sw_version
        if v is None:
            return None
        kind = {0: "dev", 64: "alpha", 128: "beta", 192: "rc", 255: "official"}.get(v & 0xFF, "dev")
        return f"{(v >> 24) & 0xFF}.{(v >> 16) & 0xFF}.{(v >> 8) & 0xFF} {kind}"

    @property
    def px4_version(self) -> str | None:
        v = self.flight_sw_version
        return None if v is None else f"{(v >> 24) & 0xFF}.{(v >> 16) & 0xFF}"

    @property
    def bytewise(self) -> bool | None:
        return None if self.capabilities is None else bool(self.capabilities & 0x10)

    def to_dict(self) -> dict:
        return {"system_id": self.system_id, "component_id": self.component_id, "autopilot": self.autopilot,
                "vehicle_type": self.vehicle_type, "version": self.version_string,
                "capabilities": self.capabilities}


_VEHICLE_TYPE_NAMES = {1: "Fixed Wing", 2: "Multi-Rotor", 13: "Multi-Rotor", 14: "Multi-Rotor", 15: "Multi-Rotor",
                       4: "Helicopter", 19: "VTOL", 20: "VTOL", 21: "VTOL", 22: "VTOL", 10: "Rover", 12: "Boat"}


def vehicle_type_name(t: int) -> str:
    return _VEHICLE_TYPE_NAMES.get(int(t), "Generic")


def vehicle_info(link: Any, timeout_s: float = 1.5) -> VehicleInfo:
    """Ids from the heartbeat and version/capabilities from AUTOPILOT_VERSION (None fields if silent)."""
    av = link.request_autopilot_version(timeout_s=timeout_s)
    return VehicleInfo(link.target_system, link.target_component, link.autopilot, link.vehicle_type,
                       None if av is None else int(av.flight_sw_version),
                       None if av is None else int(av.capabilities))


# --------------------------------------------------------------------------------------------------------
# pull


@dataclass(frozen=True)
class PullReport:
    params: ParamSet
    param_count: int
    hash_check: int | None
    n_from_list: int
    n_rerequested: int
    n_list_requests: int
    duration_s: float

    def to_dict(self) -> dict:
        return {"param_count": self.param_count, "hash_check": self.hash_check, "n_from_list": self.n_from_list,
                "n_rerequested": self.n_rerequested, "duration_s": round(self.duration_s, 3)}


def pull(link: Any, opts: ProtocolOptions = DEFAULT_OPTIONS, progress: Progress | None = None) -> PullReport:
    """Every parameter: PARAM_REQUEST_LIST, then PARAM_REQUEST_READ by index for each one missing, until the
    set is complete (LinkError when it cannot be completed or the vehicle never answers)."""
    t0 = time.monotonic()
    ts, tc = link.target_system, link.target_component
    by_index: dict[int, PX4Param] = {}
    count: int | None = None
    hash_value: int | None = None
    n_requests = 0
    idle = 0.0  # seconds waited on the link since the last new parameter
    first_deadline = 0.0

    def take(m: Any) -> bool:
        nonlocal count, hash_value
        if int(m.param_type) == MAV_PARAM_TYPE_UINT32 or param_id_str(m) == HASH_CHECK_NAME:
            hash_value = struct.unpack("<I", param_value_raw(m))[0]
            return False
        p = _param_from_msg(m)
        if p is None:
            return False
        count = int(m.param_count) if count is None else max(count, int(m.param_count))
        idx = int(m.param_index)
        if 0 <= idx < 65535 and by_index.get(idx) != p:
            new = idx not in by_index
            by_index[idx] = p
            return new
        return False

    while count is None or len(by_index) < count:
        now = time.monotonic()
        if count is None and now >= first_deadline:
            if n_requests >= opts.list_requests:
                raise LinkError(f"{link.url}: vehicle {ts} sent no parameters after {n_requests} list requests "
                                f"({opts.list_first_timeout_s:g} s each)")
            link.send("PARAM_REQUEST_LIST", target_system=ts, target_component=tc)
            n_requests += 1
            first_deadline = now + opts.list_first_timeout_s
            idle = 0.0
        t_recv = time.monotonic()
        m = link.recv(types=("PARAM_VALUE",), timeout_s=0.05)
        if m is not None and m.get_srcComponent() == tc and take(m):
            idle = 0.0
            if progress is not None:
                progress("pull", len(by_index), count or 0)
        else:
            # only the time spent waiting on the link counts: a reader that its machine (or its own progress
            # bar) stalls finds the rest of the stream buffered, not over (measured: one 0.3 s stall under load
            # after the first PARAM_VALUE made a pull re-request 881 of 882 parameters)
            idle += time.monotonic() - t_recv
        if count is not None and idle > opts.list_idle_s:
            break
        _check_link(link, opts, "parameter list")
    n_from_list = len(by_index)
    n_re = 0
    for _round in range(2):
        missing = [i for i in range(count or 0) if i not in by_index]
        if not missing:
            break
        n_re += len(missing)

        def send(idx: Hashable, _attempt: int) -> None:
            link.send("PARAM_REQUEST_READ", target_system=ts, target_component=tc, param_id=b"",
                      param_index=int(idx))

        def match(m: Any) -> Hashable | None:
            take(m)
            idx = int(m.param_index)
            return idx if idx in by_index else None

        _Window(link, missing, send, match, opts.read_attempts, replace(opts, window=2 * opts.window),
                "pull (re-request)", progress=None).run()
        if progress is not None:
            progress("pull", len(by_index), count or 0)
    still = [i for i in range(count or 0) if i not in by_index]
    if still:
        raise LinkError(f"{link.url}: parameter list incomplete: {len(still)} of {count} parameters never "
                        f"arrived after {2 * opts.read_attempts} reads each (indices {still[:10]})")
    names: dict[str, PX4Param] = {}
    for idx in sorted(by_index):
        names[by_index[idx].name] = by_index[idx]
    return PullReport(ParamSet(names[n] for n in sorted(names)), count or 0, hash_value, n_from_list, n_re,
                      n_requests, time.monotonic() - t0)


# --------------------------------------------------------------------------------------------------------
# read by name


def read_params(link: Any, names: Iterable[str], opts: ProtocolOptions = DEFAULT_OPTIONS,
                attempts: int | None = None, progress: Progress | None = None,
                what: str = "read", probe: bool = False, known_clean: bool = False,
                stats: dict | None = None) -> tuple[ParamSet, tuple[str, ...]]:
    """Current values (and types) of ``names`` by PARAM_REQUEST_READ. Returns (found, not answered).
    ``probe``: names may not exist (see ``ProtocolOptions.quick_absent_attempts``). ``stats`` (a dict) receives
    ``clean``: True when every answered name answered its first request."""
    ts, tc = link.target_system, link.target_component
    got: dict[str, PX4Param] = {}
    wanted = list(dict.fromkeys(names))
    want = set(wanted)

    def send(name: Hashable, _attempt: int) -> None:
        link.send("PARAM_REQUEST_READ", target_system=ts, target_component=tc, param_id=str(name).encode("ascii"),
                  param_index=-1)

    def match(m: Any) -> Hashable | None:
        p = _param_from_msg(m)
        if p is None or p.name not in want:
            return None
        got[p.name] = p
        return p.name

    w = _Window(link, wanted, send, match, attempts or opts.read_attempts, opts, what, progress=progress,
                quick_absent=probe, known_clean=known_clean).run()
    if stats is not None:
        stats["clean"] = w.clean
    return ParamSet(got[n] for n in wanted if n in got), tuple(w.failed)


# --------------------------------------------------------------------------------------------------------
# set + verify


@dataclass
class _SetResult:
    verified: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    unknown: list[str] = field(default_factory=list)
    attempted: list[str] = field(default_factory=list)
    last_seen: dict[str, PX4Param] = field(default_factory=dict)
    n_sent: int = 0
    n_retries: int = 0
    n_reread: int = 0


def _set_and_verify(link: Any, targets: list[PX4Param], opts: ProtocolOptions, attempts: int, what: str,
                    progress: Progress | None, stop_on_failure: bool) -> _SetResult:
    ts, tc = link.target_system, link.target_component
    by_name = {p.name: p for p in targets}
    raw = {p.name: encode_bits(p.value, p.type) for p in targets}
    res = _SetResult()

    def send(name: Hashable, _attempt: int) -> None:
        p = by_name[name]
        link.send("PARAM_SET", target_system=ts, target_component=tc, param_id=p.name,
                  param_value_raw=raw[p.name], param_type=int(p.type))

    def match(m: Any) -> Hashable | None:
        name = param_id_str(m)
        if name not in by_name:
            return None
        p = _param_from_msg(m)
        if p is not None:
            res.last_seen[name] = p
        if int(m.param_type) == int(by_name[name].type) and param_value_raw(m) == raw[name]:
            return name
        return None  # an older echo/duplicate, or PX4 ignored the set: keep waiting

    w = _Window(link, [p.name for p in targets], send, match, attempts, opts, what, progress=progress,
                stop_on_failure=stop_on_failure, unknown_key=lambda n: n if n in by_name else None).run()
    res.verified = list(w.done)
    res.unknown = list(w.unknown)
    res.attempted = [p.name for p in targets if p.name in w.sent]
    res.n_sent, res.n_retries = w.n_sent, w.n_retries
    if w.failed:
        # echoes may have been lost while the set itself arrived: re-read before calling it a failure
        res.n_reread = len(w.failed)
        found, _ = read_params(link, w.failed, opts, what=f"{what} (re-read)")
        for name in w.failed:
            p = found.get(name)
            if p is not None:
                res.last_seen[name] = p
            if p is not None and p.type is by_name[name].type and encode_bits(p.value, p.type) == raw[name]:
                res.verified.append(name)
            else:
                res.failed.append(name)
    return res


# --------------------------------------------------------------------------------------------------------
# push


@dataclass(frozen=True)
class RollbackReport:
    restored: tuple[str, ...]  # verified back at the backup value
    gone: tuple[str, ...]  # parameters that appeared during the push and disappeared again (as before)
    failed: tuple[str, ...]  # NOT restored: the vehicle differs from the backup here

    @property
    def ok(self) -> bool:
        return not self.failed

    def to_dict(self) -> dict:
        return {"ok": self.ok, "restored": list(self.restored), "gone": list(self.gone), "failed": list(self.failed)}


@dataclass(frozen=True)
class PushReport:
    """Outcome of :func:`push`. ``status``: ``done``, ``nothing_to_do``, ``dry_run``, ``rolled_back`` (a
    verification failed, the push was interrupted or its link lost; the vehicle is back at the backup),
    ``rollback_failed`` (it is not: see ``rollback.failed`` and ``rollback_stopped``), ``rollback_abandoned``
    (a further interruption stopped the rollback: the vehicle may be partly changed)."""

    status: str
    plan: UploadPlan
    stages: tuple[UploadPlan, ...]
    verified: tuple[str, ...]
    failed: tuple[str, ...]
    unknown: tuple[str, ...]
    appeared: tuple[str, ...]
    reboot_required: tuple[str, ...]
    rebooted: bool
    verified_after_reboot: bool | None
    rollback: RollbackReport | None
    backup: Any
    n_sets_sent: int
    n_retries: int
    duration_s: float
    mismatches: Mapping[str, Any] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    interrupted: str | None = None  # the signal (``ProtocolOptions.cancel``) that stopped the push
    link_lost: str | None = None  # the link error that stopped it
    interrupted_phase: str | None = None  # "apply" or "verify"
    rollback_stopped: str | None = None  # why the rollback stopped short (abandoned, the vehicle silent)

    @property
    def ok(self) -> bool:
        return self.status in ("done", "nothing_to_do", "dry_run")

    def to_dict(self) -> dict:
        return {
            "status": self.status,
            "plan": self.plan.to_dict(),
            "stages": len(self.stages),
            "verified": list(self.verified),
            "failed": list(self.failed),
            "unknown": list(self.unknown),
            "appeared": list(self.appeared),
            "reboot_required": list(self.reboot_required),
            "rebooted": self.rebooted,
            "verified_after_reboot": self.verified_after_reboot,
            "rollback": None if self.rollback is None else self.rollback.to_dict(),
            "backup": None if self.backup is None else str(self.backup),
            "n_sets_sent": self.n_sets_sent,
            "n_retries": self.n_retries,
            "duration_s": round(self.duration_s, 3),
            "mismatches": {k: v for k, v in self.mismatches.items()},
            "interrupted": self.interrupted,
            "link_lost": self.link_lost,
            "interrupted_phase": self.interrupted_phase,
            "rollback_stopped": self.rollback_stopped,
            "warnings": list(self.warnings),
        }


def _settle(link: Any, opts: ProtocolOptions) -> None:
    """Let late frames arrive (and be discarded) for ``opts.settle_s``, longer on a link whose measured round
    trip says resends may still be queued (:meth:`LinkTiming.settle_s`)."""
    deadline = time.monotonic() + link_timing(link).settle_s(opts)
    while (left := deadline - time.monotonic()) > 0:
        _check_cancel(opts)
        link.recv(timeout_s=min(left, 0.05))


def _settled_read_back(link: Any, expected: Mapping[str, PX4Param], opts: ProtocolOptions,
                       what: str) -> tuple[list[str], list[str]]:
    """Wait ``opts.settle_s`` for delayed sets, then read every name of ``expected`` once more: (the names whose
    value on the vehicle now differs, the names that did not answer)."""
    if not expected:
        return [], []
    _settle(link, opts)
    found, _ = read_params(link, expected.keys(), opts, what=what)
    return ([n for n, p in expected.items() if n in found and not found[n].same_value(p)],
            [n for n in expected if n not in found])


def settled_mismatches(link: Any, expected: Mapping[str, PX4Param], opts: ProtocolOptions = DEFAULT_OPTIONS,
                       what: str = "final read-back") -> list[str]:
    """Wait ``opts.settle_s`` for delayed sets, then read every name of ``expected`` once more: the names whose
    value on the vehicle now differs (a name that does not answer is not counted: its echo was verified)."""
    return _settled_read_back(link, expected, opts, what)[0]


def _rollback(link: Any, backup: Mapping[str, PX4Param], order: list[str], appeared: set[str],
              opts: ProtocolOptions, progress: Progress | None) -> RollbackReport:
    """Set every touched parameter back (latest stage first), verify the echoes, then settle and read back."""
    targets = [backup[n] for n in order if n in backup]
    res = _set_and_verify(link, targets, opts, opts.rollback_attempts, "rollback", progress, stop_on_failure=False)
    restored = set(res.verified)
    # a delayed set of the push may land after its rollback was echoed: read back, set again what moved. A name
    # that does not answer the read-back is not confirmed: it is checked below with the others not restored
    # (an appeared parameter that vanished when its count was set back is gone, not restored)
    for _ in range(3):
        moved, silent = _settled_read_back(link, {n: backup[n] for n in restored}, opts, "rollback read-back")
        restored.difference_update(silent)
        if not moved:
            break
        again = _set_and_verify(link, [backup[n] for n in moved], opts, opts.rollback_attempts, "rollback",
                                progress, stop_on_failure=False)
        restored.difference_update(set(moved) - set(again.verified))
    else:
        moved, silent = _settled_read_back(link, {n: backup[n] for n in restored}, opts, "rollback read-back")
        restored.difference_update(moved + silent)
    # parameters that appeared during the push vanish again when their count is restored: that is "as before"
    missing = [n for n in order if n in backup and n not in restored]
    gone: list[str] = []
    failed: list[str] = []
    if missing:
        found, _ = read_params(link, missing, opts, attempts=opts.name_probe_attempts, what="rollback check")
        for n in missing:
            p = found.get(n)
            if p is None and n in appeared:
                gone.append(n)
            elif p is not None and p.same_value(backup[n]) and p.type is backup[n].type:
                restored.add(n)
            else:
                failed.append(n)
    return RollbackReport(tuple(n for n in order if n in restored), tuple(gone), tuple(failed))


def push(
    link: Any,
    desired: Mapping[str, PX4Param],
    *,
    backup: Callable[[ParamSet], Any] | None = None,
    force: bool = False,
    dry_run: bool = False,
    reboot: bool = False,
    reboot_required: Callable[[str], bool] | Iterable[str] = (),
    opts: ProtocolOptions = DEFAULT_OPTIONS,
    progress: Progress | None = None,
    known_name: Callable[[str], bool] | None = None,
    skip_unknown: bool = False,
) -> PushReport:
    """Plan, back up, apply, verify; roll back on any failure.

    ``known_name``: names the vehicle lacks are checked with it (a parameter of the vehicle's firmware that
    may appear after other changes, or a misspelt one): unknown names raise :class:`UnknownNamesError` before
    anything is sent, unless ``skip_unknown`` (then they are left out, with a warning).

    ``backup`` is called with the vehicle's current values of every parameter the plan touches *before* the
    first PARAM_SET (the CLI writes a timestamped .params file); its return value (e.g. the path) is kept in
    the report. It is called again with the grown set when later stages touch more parameters.
    Raises VehicleArmedError if the vehicle is armed (unless ``force``), InputError when file values do not fit
    the vehicle's types (nothing sent), LinkError when the link is lost and :class:`Interrupted` on an
    interruption (``opts.cancel``) before the first PARAM_SET (nothing sent). After it, a lost link or an
    interruption rolls back like a failed verification (status ``rolled_back``, ``rollback_failed`` or
    ``rollback_abandoned``, with ``interrupted`` / ``link_lost`` set).
    """
    t0 = time.monotonic()
    warnings: list[str] = []
    if link.armed and not force and not dry_run:
        raise VehicleArmedError(f"vehicle {link.target_system} is armed: refusing to change parameters "
                                "(disarm, or use --force)")
    want = ParamSet(desired.values()) if not isinstance(desired, ParamSet) else desired
    st: dict = {}
    current, absent = read_params(link, want.keys(), opts, attempts=opts.name_probe_attempts, progress=progress,
                                  what="plan", probe=True, stats=st)
    if absent and not st.get("clean"):  # unknown names get no reply; on a lossy link a real one may have lost all
        more, _ = read_params(link, absent, opts, attempts=opts.name_probe_attempts, what="plan (re-read)")
        current = current.updated(more.values())
    plan = plan_upload(want, current, reboot_required)
    unknown_names = sorted(p.name for p in plan.not_on_vehicle if known_name is not None and not known_name(p.name))
    if unknown_names and not skip_unknown:
        raise UnknownNamesError(unknown_names)
    if unknown_names:
        warnings.append(f"{len(unknown_names)} name(s) neither on the vehicle nor known PX4 parameters, skipped: "
                        f"{', '.join(unknown_names[:8])}")
        want = ParamSet(p for p in want.values() if p.name not in set(unknown_names))
        plan = plan_upload(want, current, reboot_required)
    if plan.type_conflicts:
        d, v = plan.type_conflicts[0]
        raise InputError(f"{len(plan.type_conflicts)} value(s) do not fit the vehicle's parameter types, e.g. "
                         f"{d.name} = {d.value!r} ({d.type.name} in the file, {v.type.name} on the vehicle); "
                         "nothing sent")
    if plan.converted:
        warnings.append(f"{len(plan.converted)} parameter(s) written with another type in the file; the "
                        f"vehicle's type is used: {', '.join(plan.converted[:8])}")

    def report(status: str, **kw: Any) -> PushReport:
        base = dict(status=status, plan=plan, stages=(), verified=(), failed=(),
                    unknown=tuple(p.name for p in plan.not_on_vehicle), appeared=(),
                    reboot_required=plan.reboot_required, rebooted=False, verified_after_reboot=None,
                    rollback=None, backup=None, n_sets_sent=0, n_retries=0, duration_s=time.monotonic() - t0,
                    warnings=tuple(warnings))
        base.update(kw)
        return PushReport(**base)

    if dry_run:
        return report("dry_run")
    if not plan.changes:
        if plan.not_on_vehicle:
            warnings.append(f"{len(plan.not_on_vehicle)} parameter(s) not on the vehicle")
        return report("nothing_to_do")

    backup_values: dict[str, PX4Param] = {}
    order: list[str] = []  # names in the order they were touched (for a rollback, latest first)
    appeared: set[str] = set()
    verified: list[str] = []
    stages: list[UploadPlan] = []
    counts = {"sent": 0, "retries": 0}
    ref: dict[str, Any] = {"backup": None}
    remaining = {p.name: p for p in plan.not_on_vehicle}
    mismatches: dict[str, Any] = {}

    def rolled_back(failed: Iterable[str], **kw: Any) -> PushReport:
        rb, why, abandoned = _rollback_transaction(link, backup_values, list(reversed(order)), appeared, opts,
                                                   progress)
        status = "rolled_back" if rb.ok else "rollback_abandoned" if abandoned else "rollback_failed"
        kw.setdefault("reboot_required", tuple(n for s in stages for n in s.reboot_required))
        return report(status, stages=tuple(stages), verified=tuple(n for n in verified if n not in set(failed)),
                      failed=tuple(failed), appeared=tuple(sorted(appeared)), unknown=tuple(sorted(remaining)),
                      rollback=rb, backup=ref["backup"], n_sets_sent=counts["sent"], n_retries=counts["retries"],
                      mismatches=mismatches, rollback_stopped=why, **kw)

    phase = {"name": "plan"}
    try:
        return _apply(link, plan, opts, progress, reboot, reboot_required, backup, backup_values, order, appeared,
                      verified, stages, counts, ref, remaining, mismatches, warnings, rolled_back, report, phase,
                      plan_clean=bool(st.get("clean")))
    except Interrupted as exc:
        if not order:
            raise  # nothing was sent: the vehicle is as it was
        return rolled_back([], interrupted=str(exc.reason), interrupted_phase=phase["name"])
    except LinkError as exc:
        if not order:
            raise
        return rolled_back([], link_lost=str(exc), interrupted_phase=phase["name"])


def _apply(link: Any, plan: UploadPlan, opts: ProtocolOptions, progress: Progress | None, reboot: bool,
           reboot_required: Any, backup: Callable[[ParamSet], Any] | None, backup_values: dict[str, PX4Param],
           order: list[str], appeared: set[str], verified: list[str], stages: list[UploadPlan], counts: dict,
           ref: dict, remaining: dict[str, PX4Param], mismatches: dict[str, Any], warnings: list[str],
           rolled_back: Callable[..., "PushReport"], report: Callable[..., "PushReport"],
           phase: dict, plan_clean: bool) -> "PushReport":
    """The stages of a push after its plan (see :func:`push`); ``order`` lists every name that may have been
    set so far, before its PARAM_SET goes out, so that an interruption anywhere rolls back all of them."""
    stage_plan = plan
    res: _SetResult | None = None
    for stage in range(opts.max_stages + 1):
        if stage_plan.changes:
            stages.append(stage_plan)
            for c in stage_plan.changes:
                backup_values.setdefault(c.name, c.current_param)
            if backup is not None:
                ref["backup"] = backup(ParamSet(backup_values[n] for n in sorted(backup_values)))
            targets = [c.target_param for c in stage_plan.changes]
            phase["name"] = "apply"
            # every name of the stage counts as touched while its PARAM_SETs go out (an interruption rolls them all
            # back); once the stage returns, only those actually sent
            n_before = len(order)
            order.extend(t.name for t in targets if t.name not in order)
            res = _set_and_verify(link, targets, opts, opts.set_attempts, "push", progress, stop_on_failure=True)
            sent = set(res.attempted)
            order[n_before:] = [n for n in order[n_before:] if n in sent]
            counts["sent"] += res.n_sent
            counts["retries"] += res.n_retries
            verified.extend(res.verified)
            failed = list(res.failed) + list(res.unknown)
            if failed:
                for n in failed:
                    seen = res.last_seen.get(n)
                    mismatches[n] = {"target": next(t.value for t in targets if t.name == n),
                                     "vehicle": None if seen is None else seen.value}
                return rolled_back(failed)
        if not remaining or stage == opts.max_stages or not stage_plan.changes:
            break
        # parameters that were missing may exist now (CA_* after CA_ROTOR_COUNT): first ask for them by name
        # (cheap; also recovers a name whose read replies were all lost), then re-list for the rest
        pst: dict = {}
        n_retries = res.n_retries if res is not None else 0
        probed, _ = read_params(link, remaining.keys(), opts, attempts=opts.name_probe_attempts,
                                what="re-read missing", probe=True, stats=pst,
                                known_clean=plan_clean and n_retries == 0)
        listed = probed
        link_clean = n_retries == 0 and bool(pst.get("clean"))
        if len(probed) < len(remaining) and not link_clean:
            listed = pull(link, opts, progress=None).params
        now_there = {n: p for n, p in remaining.items() if n in listed}
        if not now_there:
            break
        appeared.update(now_there)
        for n in now_there:
            del remaining[n]
        stage_plan = plan_upload(ParamSet(now_there.values()), listed, reboot_required)
        if stage_plan.type_conflicts:
            for d, v in stage_plan.type_conflicts:
                warnings.append(f"{d.name}: value {d.value!r} does not fit the vehicle's type {v.type.name}; "
                                "not set")
                remaining[d.name] = d  # reported with the parameters that were not set
            stage_plan = UploadPlan(stage_plan.changes, stage_plan.unchanged, (), (), stage_plan.converted)
    all_reboot = tuple(n for s in stages for n in s.reboot_required)
    rebooted = False
    verified_after: bool | None = None
    phase["name"] = "verify"
    if reboot and all_reboot:
        reboot_and_wait(link, opts)
        rebooted = True
        targets = {c.name: c.target_param for s in stages for c in s.changes}
        found, not_answered = read_params(link, targets.keys(), opts, what="verify after reboot")
        bad = [n for n, p in targets.items() if n not in found or not found[n].same_value(p)]
        verified_after = not bad
        if bad:
            for n in bad:
                seen = found.get(n)
                mismatches[n] = {"target": targets[n].value, "vehicle": None if seen is None else seen.value}
            return rolled_back(bad, rebooted=True, verified_after_reboot=False, reboot_required=all_reboot)
    if not rebooted:
        # a delayed set may still land after its echo was verified: settle, read everything back once more
        final = {c.name: c.target_param for s in stages for c in s.changes if c.name in set(verified)}
        moved = settled_mismatches(link, final, opts)
        if moved:
            for n in moved:
                mismatches[n] = {"target": final[n].value, "vehicle": "changed after its echo"}
            return rolled_back(moved, reboot_required=all_reboot)
    if remaining:
        warnings.append(f"{len(remaining)} parameter(s) not on the vehicle, not set: {', '.join(sorted(remaining)[:8])}")
    return report("done", stages=tuple(stages), verified=tuple(verified), unknown=tuple(sorted(remaining)),
                  appeared=tuple(sorted(appeared)), backup=ref["backup"], n_sets_sent=counts["sent"],
                  n_retries=counts["retries"], reboot_required=all_reboot, rebooted=rebooted,
                  verified_after_reboot=verified_after, mismatches=mismatches)


def _rollback_transaction(link: Any, backup: Mapping[str, PX4Param], order: list[str], appeared: set[str],
                          opts: ProtocolOptions,
                          progress: Progress | None) -> tuple[RollbackReport, str | None, bool]:
    """:func:`_rollback` until every name is back, or until the vehicle has said nothing at all for
    ``opts.rollback_link_timeout_s`` (a cut link that comes back is rolled back when it does), or until a
    further interruption. Returns (the last round's report, why it stopped short or None, whether an
    interruption abandoned it).

    A round that fails while the vehicle still answers (it refuses a set) is final; a round that fails while
    the link is silent is repeated. Interruptions seen before the rollback started do not stop it: only a new
    one (a second Ctrl-C) does."""
    seen = tuple(opts.cancel() or ()) if opts.cancel is not None else ()
    outer = opts.cancel
    ropts = replace(opts, link_timeout_s=opts.rollback_link_timeout_s,
                    cancel=None if outer is None else (lambda: tuple(outer() or ())[len(seen):]))
    everything = RollbackReport((), (), tuple(n for n in order if n in backup))
    try:
        while True:
            rb = _rollback(link, backup, order, appeared, ropts, progress)
            if rb.ok:
                return rb, None, False
            idle = time.monotonic() - link.last_rx_s
            if idle < ROLLBACK_SILENT_S:
                return rb, None, False  # the vehicle answers and refuses: repeating would not change that
            if idle > opts.rollback_link_timeout_s:
                return rb, f"nothing from vehicle {link.target_system} for {idle:.1f} s", False
    except Interrupted as exc:
        return everything, f"a further {exc.reason}", True
    except LinkError as exc:
        return everything, str(exc), False


def reboot_and_wait(link: Any, opts: ProtocolOptions = DEFAULT_OPTIONS) -> float:
    """MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN(1); wait for the ACK, the heartbeat to stop and to come back.
    Returns the seconds until the vehicle was back. LinkError on timeout or a refused reboot."""
    t0 = time.monotonic()
    ts, tc = link.target_system, link.target_component
    ack = None
    for _ in range(5):
        link.send("COMMAND_LONG", target_system=ts, target_component=tc, command=MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN,
                  confirmation=0, param1=1, param2=0, param3=0, param4=0, param5=0, param6=0, param7=0)
        deadline = time.monotonic() + 0.5
        while time.monotonic() < deadline:
            m = link.recv(types=("COMMAND_ACK",), timeout_s=max(0.0, deadline - time.monotonic()))
            if m is not None and int(m.command) == MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
                ack = m
                break
        if ack is not None:
            break
    if ack is None:
        raise LinkError(f"{link.url}: no answer to the reboot command")
    if int(ack.result) != 0:
        raise LinkError(f"{link.url}: vehicle refused to reboot (MAV_RESULT {int(ack.result)})")
    # the vehicle goes silent (nothing at all for REBOOT_SILENCE_S), then heartbeats come back
    went_down = False
    deadline = t0 + opts.reboot_timeout_s
    while time.monotonic() < deadline:
        m = link.recv(types=("HEARTBEAT",), timeout_s=0.05)
        now = time.monotonic()
        if not went_down:
            went_down = now - link.last_rx_s >= REBOOT_SILENCE_S
        elif m is not None and m.get_srcComponent() == tc:
            return now - t0
    what = "come back" if went_down else "go down"
    raise LinkError(f"{link.url}: vehicle did not {what} within {opts.reboot_timeout_s:g} s after the reboot command")
