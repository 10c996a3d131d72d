"""Reading parameters from the vehicle: every one (:func:`pull`: PARAM_REQUEST_LIST, then PARAM_REQUEST_READ by
index for the ones the stream missed) or some by name (:func:`read_params`).

Values are bytewise and kept bit for bit (:func:`~tricopter_gcs.link.param_wire.param_from_msg`); the stream's
``_HASH_CHECK`` (a UINT32) is reported, not kept. An unknown name gets no PARAM_VALUE at all from PX4: a read
of it fails after bounded retries (``docs/px4-facts.md`` A).
"""
from __future__ import annotations

import struct
import time
from dataclasses import dataclass, replace
from typing import Any, Hashable, Iterable

from tricopter_gcs.errors import LinkError
from tricopter_gcs.link.param_options import DEFAULT_OPTIONS, Progress, ProtocolOptions, check_link
from tricopter_gcs.link.param_wire import param_from_msg, param_id_str, param_value_raw
from tricopter_gcs.link.request_window import RequestWindow
from tricopter_gcs.px4.params import PX4Param, ParamSet

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from tricopter_gcs.link.protocol import MavLink

__all__ = ["PullReport", "pull", "read_params", "HASH_CHECK_NAME"]

from tricopter_gcs.px4.modes import HASH_CHECK_NAME, MAV_PARAM_TYPE_UINT32  # noqa: E402 - re-exported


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


def pull(link: MavLink, opts: ProtocolOptions = DEFAULT_OPTIONS, progress: Progress | None = None) -> PullReport:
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
        p = param_from_msg(m)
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
            # bar) stalls finds the rest of the stream buffered, not over
            idle += time.monotonic() - t_recv
        if count is not None and idle > opts.list_idle_s:
            break
        check_link(link, opts, "parameter list")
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

        RequestWindow(link, missing, send, match, opts.read_attempts, replace(opts, window=2 * opts.window),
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


def read_params(link: MavLink, names: Iterable[str], opts: ProtocolOptions = DEFAULT_OPTIONS,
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
        p = param_from_msg(m)
        if p is None or p.name not in want:
            return None
        got[p.name] = p
        return p.name

    w = RequestWindow(link, wanted, send, match, attempts or opts.read_attempts, opts, what, progress=progress,
                      quick_absent=probe, known_clean=known_clean).run()
    if stats is not None:
        stats["clean"] = w.clean
    return ParamSet(got[n] for n in wanted if n in got), tuple(w.failed)
