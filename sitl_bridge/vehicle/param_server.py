"""PX4's parameter responder as pure logic: received MAVLink messages in, messages to send out.

Behaviour follows PX4's ``mavlink_parameters.cpp`` as documented and as measured on PX4 v1.16.0 SITL
(``docs/px4-facts.md`` A):

* PARAM_REQUEST_LIST: first the pseudo-parameter ``_HASH_CHECK`` (type UINT32 = 5, index 65535, value =
  CRC32 of the used parameters), then every *used* parameter in index order, ``param_count`` = number of used
  parameters. A second list request while one is streaming restarts the stream without the hash. A PARAM_SET
  of ``_HASH_CHECK`` stops the stream (QGC's cache hit).
* INT32 values travel bytewise (the 4 bytes of the int in the float field).
* PARAM_SET: accepted only when ``param_type`` equals the parameter's type (otherwise silently ignored);
  answered by the PARAM_VALUE echo and a duplicate 10-20 ms later. An unknown name gets no PARAM_VALUE but
  STATUSTEXT ``[pm] unknown param: NAME``.
* PARAM_REQUEST_READ: by name (index -1; unknown name: no reply at all) or by used index (out of range:
  STATUSTEXT ``[pm] unknown param ID: n``).
* Target check: ``target_system`` must be ours, ``target_component`` ours or 0.
* Optional dependent groups: parameters ``CA_ROTOR<i>_*`` are used only for ``i < CA_ROTOR_COUNT`` and
  ``CA_SV_TL<i>_*`` only for ``i < CA_SV_TL_COUNT``, so setting the count makes new parameters appear (and
  ``param_count`` change), as PX4's control allocator does.

Test switches: :attr:`armed` (reported by the vehicle's heartbeat), :attr:`accept_sets` (False: sets are
silently ignored) and :meth:`stop_accepting_sets_after` (a failure half-way through an upload).

No sockets, no files, no clock: the caller passes ``now_s`` and sends what :meth:`handle` and :meth:`poll`
return. Persistence: :meth:`snapshot` gives the values to save, :meth:`from_snapshot` restores them, and
``on_change`` is called after every accepted set (the runner saves atomically). Messages are
:class:`Outgoing` records: PARAM_VALUE carries ``param_value_raw`` (4 bytes) so no float conversion can alter
an INT32's bits.
"""
from __future__ import annotations

import heapq
import random
import re
import struct
import zlib
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping

from tricopter_gcs.px4.param_codec import decode_bits, encode_bits
from tricopter_gcs.px4.params import PX4Param, ParamSet, ParamType

__all__ = ["Outgoing", "PX4ParamServer", "DEPENDENT_GROUPS", "HASH_CHECK_NAME", "MAV_PARAM_TYPE_UINT32"]

from tricopter_gcs.px4.modes import HASH_CHECK_NAME, MAV_PARAM_TYPE_UINT32  # noqa: E402 - re-exported
MAV_SEVERITY_INFO = 6
MAV_SEVERITY_ERROR = 3

#: (count parameter, regex whose group 1 is the instance index): instance i is used iff i < count
DEPENDENT_GROUPS: tuple[tuple[str, str], ...] = (
    ("CA_ROTOR_COUNT", r"^CA_ROTOR(\d+)_"),
    ("CA_SV_TL_COUNT", r"^CA_SV_TL(\d+)_"),
    ("CA_SV_CS_COUNT", r"^CA_SV_CS(\d+)_"),
)


@dataclass(order=True)
class Outgoing:
    """A message to send at ``due_s`` (the caller's clock): ``name`` and ``fields`` for
    :meth:`tricopter_gcs.link.param_wire.ParamCodec.encode`."""

    due_s: float
    seq: int
    name: str = field(compare=False)
    fields: dict = field(compare=False, default_factory=dict)


def _param_id(msg: Any) -> str:
    pid = msg.param_id
    if isinstance(pid, bytes):
        pid = pid.decode("ascii", "replace")
    return pid.split("\x00", 1)[0]


class PX4ParamServer:
    """The parameter store and protocol of one PX4 autopilot component.

    Parameters
    ----------
    params : the firmware's parameters (name, type, current value); see
        :func:`sitl_bridge.vehicle.param_defaults.default_px4_params`.
    system_id, component_id : our MAVLink ids (PX4: 1, 1).
    dependent_groups : see :data:`DEPENDENT_GROUPS`; ``()`` makes every parameter always used.
    list_rate_hz : PARAM_VALUE messages per second while streaming a list (PX4 SITL measured ~230/s).
    duplicate_delay_s : (min, max) delay of the duplicate PARAM_VALUE after an accepted set.
    seed : for the duplicate delays.
    on_change : called with the changed :class:`PX4Param` after every accepted set.
    """

    def __init__(
        self,
        params: Iterable[PX4Param] | Mapping[str, PX4Param],
        *,
        system_id: int = 1,
        component_id: int = 1,
        dependent_groups: Iterable[tuple[str, str]] = DEPENDENT_GROUPS,
        list_rate_hz: float = 2000.0,
        duplicate_delay_s: tuple[float, float] = (0.010, 0.020),
        seed: int = 0,
        on_change: Callable[[PX4Param], None] | None = None,
    ) -> None:
        ps = params.values() if isinstance(params, Mapping) else params
        self._types: dict[str, ParamType] = {}
        self._raw: dict[str, bytes] = {}
        for p in ps:
            self._types[p.name] = p.type
            self._raw[p.name] = encode_bits(p.value, p.type)
        self._defaults = dict(self._raw)
        self.system_id = system_id
        self.component_id = component_id
        self._groups = [(c, re.compile(rx)) for c, rx in dependent_groups if c in self._types]
        self.list_rate_hz = float(list_rate_hz)
        self.duplicate_delay_s = duplicate_delay_s
        self._rng = random.Random(seed)
        self.on_change = on_change
        self._out: list[Outgoing] = []
        self._seq = 0
        self._stream_gen = 0
        self.armed = False
        self.accept_sets = True
        self._fault_after: int | None = None
        self._resume_after: int | None = None
        self._ignore_left: int | None = None
        self._untouched_only = False
        self._touched = set()
        self.sets_accepted = 0
        self.sets_ignored = 0
        self.reboot_requested = False
        self._reindex()

    # -- store -------------------------------------------------------------------------------------
    def _is_used(self, name: str) -> bool:
        for count_name, rx in self._groups:
            m = rx.match(name)
            if m:
                count = decode_bits(self._raw[count_name], self._types[count_name])
                return int(m.group(1)) < int(count)
        return True

    def _reindex(self) -> None:
        self._used = [n for n in sorted(self._types) if self._is_used(n)]
        self._index = {n: i for i, n in enumerate(self._used)}

    @property
    def param_count(self) -> int:
        """Number of used parameters (PX4's ``param_count``)."""
        return len(self._used)

    def used_names(self) -> list[str]:
        return list(self._used)

    def is_used(self, name: str) -> bool:
        """``name`` is a parameter the vehicle has now (listed, answered)."""
        return name in self._index

    def value(self, name: str) -> int | float:
        return decode_bits(self._raw[name], self._types[name])

    def raw(self, name: str) -> bytes:
        return self._raw[name]

    def param(self, name: str) -> PX4Param:
        return PX4Param(name, self.value(name), self._types[name])

    def params(self, used_only: bool = True) -> ParamSet:
        names = self._used if used_only else sorted(self._types)
        return ParamSet(self.param(n) for n in names)

    def set_local(self, name: str, value: int | float) -> None:
        """Change a value as the vehicle itself would (no message)."""
        self._raw[name] = encode_bits(value, self._types[name])
        self._reindex()

    def hash_check(self) -> int:
        """CRC32 over name and value bytes of the used parameters (PX4's ``param_hash_check``)."""
        crc = 0
        for n in self._used:
            crc = zlib.crc32(n.encode("ascii") + self._raw[n], crc)
        return crc

    # -- persistence -------------------------------------------------------------------------------
    def snapshot(self) -> ParamSet:
        """Every parameter whose value differs from the firmware default (what PX4 saves)."""
        return ParamSet(self.param(n) for n in sorted(self._types) if self._raw[n] != self._defaults[n])

    def load_snapshot(self, saved: Mapping[str, PX4Param]) -> list[str]:
        """Apply saved values (unknown names or other types are skipped and returned)."""
        skipped = []
        for name, p in saved.items():
            if self._types.get(name) is not p.type:
                skipped.append(name)
                continue
            self._raw[name] = encode_bits(p.value, p.type)
        self._reindex()
        return skipped

    # -- fault switches ----------------------------------------------------------------------------
    def stop_accepting_sets_after(self, n_sets: int | None, resume_after_ignored: int | None = None,
                                  untouched_only: bool = False) -> None:
        """After ``n_sets`` more accepted sets, ignore further sets silently (``n_sets`` None: no fault).

        ``resume_after_ignored`` = k: accept sets again after ignoring k of them (a vehicle busy for a while);
        ``untouched_only``: keep accepting sets of parameters changed before the fault (so a rollback of them
        works) and ignore the others for good. Without either the fault lasts until :attr:`accept_sets` is
        set True again."""
        self._fault_after = None if n_sets is None else self.sets_accepted + int(n_sets)
        self._resume_after = resume_after_ignored
        self._untouched_only = untouched_only
        self._touched: set[str] = set()

    def _sets_blocked(self, name: str) -> bool:
        if self._fault_after is not None and self.sets_accepted >= self._fault_after:
            self.accept_sets = False
            self._fault_after = None
            self._ignore_left = self._resume_after
        if not self.accept_sets:
            if self._untouched_only and name in self._touched:
                return False
            if self._ignore_left is not None:
                if self._ignore_left <= 0:
                    self.accept_sets = True
                    self._ignore_left = None
                    return False
                self._ignore_left -= 1
            return True
        return False

    # -- output ------------------------------------------------------------------------------------
    def _emit(self, due_s: float, name: str, **fields: Any) -> None:
        self._seq += 1
        heapq.heappush(self._out, Outgoing(due_s, self._seq, name, fields))

    def _param_value(self, name: str, due_s: float, gen: int | None = None) -> None:
        fields = dict(param_id=name, param_value_raw=self._raw[name], param_type=int(self._types[name]),
                      param_count=self.param_count, param_index=self._index.get(name, 65535))
        if gen is not None:
            fields["_stream"] = gen
        self._emit(due_s, "PARAM_VALUE", **fields)

    def _statustext(self, due_s: float, text: str, severity: int = MAV_SEVERITY_INFO) -> None:
        self._emit(due_s, "STATUSTEXT", severity=severity, text=text.encode("ascii")[:50], id=0, chunk_seq=0)

    def send_value(self, name: str, now_s: float) -> list[Outgoing]:
        """Queue a PARAM_VALUE of ``name``'s current value (a refused set's answer); returns what is due now."""
        self._param_value(name, now_s)
        return self.poll(now_s)

    def send_statustext(self, text: str, now_s: float, severity: int = MAV_SEVERITY_INFO) -> list[Outgoing]:
        """Queue a STATUSTEXT (at most 50 characters); returns what is due now."""
        self._statustext(now_s, text, severity)
        return self.poll(now_s)

    def poll(self, now_s: float) -> list[Outgoing]:
        """Messages due at ``now_s`` (in order). Stale list-stream entries are dropped."""
        out = []
        while self._out and self._out[0].due_s <= now_s:
            o = heapq.heappop(self._out)
            gen = o.fields.pop("_stream", None)
            if gen is not None:
                if gen != self._stream_gen:
                    continue  # a restarted or stopped stream
                name = o.fields["param_id"]
                if name == HASH_CHECK_NAME:
                    o.fields.update(param_value_raw=struct.pack("<I", self.hash_check()), param_count=self.param_count)
                elif name in self._index:  # values and indices as they are now
                    o.fields.update(param_value_raw=self._raw[name], param_count=self.param_count,
                                    param_index=self._index[name])
                else:
                    continue
            out.append(o)
        return out

    def next_due_s(self) -> float | None:
        return self._out[0].due_s if self._out else None

    # -- input -------------------------------------------------------------------------------------
    def _for_us(self, msg: Any) -> bool:
        ts = getattr(msg, "target_system", None)
        tc = getattr(msg, "target_component", None)
        return ts == self.system_id and tc in (self.component_id, 0)

    def handle(self, msg: Any, now_s: float, raw_value: bytes | None = None) -> list[Outgoing]:
        """Process one received message (a pymavlink message or anything with the same attributes).
        ``raw_value`` is the 4 bytes of a PARAM_SET's ``param_value`` when known (exact INT32 bits);
        without it the float field is packed. Returns the messages due now (same as :meth:`poll`)."""
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST" and self._for_us(msg):
            self._start_list(now_s)
        elif kind == "PARAM_REQUEST_READ" and self._for_us(msg):
            self._read(msg, now_s)
        elif kind == "PARAM_SET" and self._for_us(msg):
            raw = raw_value if raw_value is not None else struct.pack("<f", float(msg.param_value))
            self._set(_param_id(msg), int(msg.param_type), bytes(raw), now_s)
        return self.poll(now_s)

    def _start_list(self, now_s: float) -> None:
        streaming = any(o.fields.get("_stream") == self._stream_gen for o in self._out)
        self._stream_gen += 1
        gen = self._stream_gen
        dt = 1.0 / self.list_rate_hz if self.list_rate_hz > 0 else 0.0
        t = now_s
        if not streaming:
            self._seq += 1
            heapq.heappush(self._out, Outgoing(t, self._seq, "PARAM_VALUE", dict(
                param_id=HASH_CHECK_NAME, param_value_raw=struct.pack("<I", self.hash_check()),
                param_type=MAV_PARAM_TYPE_UINT32, param_count=self.param_count, param_index=65535,
                _stream=gen)))
        for name in self._used:
            t += dt
            self._param_value(name, t, gen)

    def _read(self, msg: Any, now_s: float) -> None:
        idx = int(msg.param_index)
        if idx >= 0:
            if idx < len(self._used):
                self._param_value(self._used[idx], now_s)
            else:
                self._statustext(now_s, f"[pm] unknown param ID: {idx}")
            return
        name = _param_id(msg)
        if name in self._index:  # an unused parameter (e.g. CA_ROTOR5_PX with 4 rotors) does not exist yet
            self._param_value(name, now_s)
        # unknown name: PX4 stays silent

    def _set(self, name: str, ptype: int, raw: bytes, now_s: float) -> None:
        if name == HASH_CHECK_NAME:
            self._stream_gen += 1  # stop the list stream
            return
        if name not in self._types or not self._is_used_or_settable(name):
            self._statustext(now_s, f"[pm] unknown param: {name}")
            return
        if ptype != int(self._types[name]):
            self.sets_ignored += 1
            return  # PX4: "param types mismatch" on its console only
        if self._sets_blocked(name):
            self.sets_ignored += 1
            return
        self.sets_accepted += 1
        if self.accept_sets:
            self._touched.add(name)
        old = self._raw[name]
        self._raw[name] = raw
        if old != raw and any(name == c for c, _ in self._groups):
            self._reindex()
        self._param_value(name, now_s)
        lo, hi = self.duplicate_delay_s
        self._param_value(name, now_s + self._rng.uniform(lo, hi))
        if self.on_change is not None and old != raw:
            self.on_change(self.param(name))

    def _is_used_or_settable(self, name: str) -> bool:
        return name in self._index
