"""Setting parameters and verifying them: :func:`set_and_verify` sends PARAM_SET and checks each echo, and
:func:`settled_read_back` waits for delayed sets, then reads the names back once more.

PX4's behaviour this is built for (``docs/px4-facts.md`` A): every accepted PARAM_SET produces two PARAM_VALUE
messages (echo, then a duplicate 10-20 ms later), so answers are matched by **name and value** (bytewise), never
"the next message"; a PARAM_SET whose type differs from the parameter's is silently ignored (the caller takes
the type from the vehicle); an unknown name gets STATUSTEXT ``[pm] unknown param: NAME`` and no PARAM_VALUE.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Hashable, Mapping

from tricopter_gcs.link.param_options import DEFAULT_OPTIONS, Progress, ProtocolOptions, check_cancel
from tricopter_gcs.link.param_pull import read_params
from tricopter_gcs.link.param_wire import param_from_msg, param_id_str, param_value_raw
from tricopter_gcs.link.request_window import RequestWindow, link_timing
from tricopter_gcs.px4.param_codec import encode_bits
from tricopter_gcs.px4.params import PX4Param

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from tricopter_gcs.link.protocol import MavLink

__all__ = ["SetResult", "set_and_verify", "settle", "settled_read_back", "settled_mismatches"]


@dataclass
class SetResult:
    """Outcome of :func:`set_and_verify`: names verified, failed, reported unknown by the vehicle, and sent at
    all (``attempted``); the last value the vehicle reported for each name (``last_seen``)."""

    verified: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    unknown: list[str] = field(default_factory=list)
    attempted: list[str] = field(default_factory=list)
    last_seen: dict[str, PX4Param] = field(default_factory=dict)
    n_sent: int = 0
    n_retries: int = 0


def set_and_verify(link: MavLink, targets: list[PX4Param], opts: ProtocolOptions, attempts: int, what: str,
                   progress: Progress | None, stop_on_failure: bool) -> SetResult:
    """PARAM_SET every target (in a :class:`~tricopter_gcs.link.request_window.RequestWindow`) until its echo
    carries the target's type and bytes; ``stop_on_failure``: send no further sets once one has failed."""
    ts, tc = link.target_system, link.target_component
    by_name = {p.name: p for p in targets}
    raw = {p.name: encode_bits(p.value, p.type) for p in targets}
    res = SetResult()

    def send(name: Hashable, _attempt: int) -> None:
        p = by_name[name]
        link.send("PARAM_SET", target_system=ts, target_component=tc, param_id=p.name,
                  param_value_raw=raw[p.name], param_type=int(p.type))

    def match(m: Any) -> Hashable | None:
        name = param_id_str(m)
        if name not in by_name:
            return None
        p = param_from_msg(m)
        if p is not None:
            res.last_seen[name] = p
        if int(m.param_type) == int(by_name[name].type) and param_value_raw(m) == raw[name]:
            return name
        return None  # an older echo/duplicate, or PX4 ignored the set: keep waiting

    w = RequestWindow(link, [p.name for p in targets], send, match, attempts, opts, what, progress=progress,
                      stop_on_failure=stop_on_failure, unknown_key=lambda n: n if n in by_name else None).run()
    res.verified = list(w.done)
    res.unknown = list(w.unknown)
    res.attempted = [p.name for p in targets if p.name in w.sent]
    res.n_sent, res.n_retries = w.n_sent, w.n_retries
    if w.failed:
        # echoes may have been lost while the set itself arrived: re-read before calling it a failure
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


def settle(link: MavLink, opts: ProtocolOptions) -> None:
    """Let late frames arrive (and be discarded) for ``opts.settle_s``, longer on a link whose measured round
    trip says resends may still be queued (:meth:`LinkTiming.settle_s`)."""
    deadline = time.monotonic() + link_timing(link).settle_s(opts)
    while (left := deadline - time.monotonic()) > 0:
        check_cancel(opts)
        link.recv(timeout_s=min(left, 0.05))


def settled_read_back(link: MavLink, expected: Mapping[str, PX4Param], opts: ProtocolOptions,
                      what: str, progress: Progress | None = None) -> tuple[list[str], list[str]]:
    """Wait ``opts.settle_s`` for delayed sets, then read every name of ``expected`` once more: (the names whose
    value on the vehicle now differs, the names that did not answer). ``progress`` sees the reads as ``what``."""
    if not expected:
        return [], []
    settle(link, opts)
    found, _ = read_params(link, expected.keys(), opts, what=what, progress=progress)
    return ([n for n, p in expected.items() if n in found and not found[n].same_value(p)],
            [n for n in expected if n not in found])


def settled_mismatches(link: MavLink, expected: Mapping[str, PX4Param], opts: ProtocolOptions = DEFAULT_OPTIONS,
                       what: str = "final read-back") -> list[str]:
    """Wait ``opts.settle_s`` for delayed sets, then read every name of ``expected`` once more: the names whose
    value on the vehicle now differs (a name that does not answer is not counted: its echo was verified)."""
    return settled_read_back(link, expected, opts, what)[0]
