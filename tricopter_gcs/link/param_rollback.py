"""Putting a push back: :func:`rollback` sets every touched parameter back to its backup value, verifies the
echoes, settles and reads back (a delayed set of the push may land after its rollback was echoed);
:func:`rollback_transaction` repeats that while the link is silent, so that a cut link that comes back is
rolled back when it does, and stops on a further interruption.

Parameters that appeared during the push (``CA_ROTOR<i>_*`` after ``CA_ROTOR_COUNT``) vanish again when their
count is set back: that is "as before", reported as ``gone``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any, Mapping

from tricopter_gcs.errors import LinkError
from tricopter_gcs.link.param_options import Interrupted, Progress, ProtocolOptions
from tricopter_gcs.link.param_pull import read_params
from tricopter_gcs.link.param_set import set_and_verify, settled_read_back
from tricopter_gcs.px4.params import PX4Param

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from tricopter_gcs.link.protocol import MavLink

__all__ = ["RollbackReport", "rollback", "rollback_transaction", "ROLLBACK_SILENT_S"]

#: a rollback round that failed with nothing from the vehicle for this long is repeated (the link is down)
ROLLBACK_SILENT_S = 2.0


@dataclass(frozen=True)
class RollbackReport:
    """Outcome of a rollback: each name touched by the push is restored, gone (as before the push) or failed."""

    restored: tuple[str, ...]  # verified back at the backup value
    gone: tuple[str, ...]  # parameters that appeared during the push and disappeared again (as before)
    failed: tuple[str, ...]  # NOT restored: the vehicle differs from the backup here

    @property
    def ok(self) -> bool:
        return not self.failed

    def to_dict(self) -> dict:
        return {"ok": self.ok, "restored": list(self.restored), "gone": list(self.gone), "failed": list(self.failed)}


def _restore(link: MavLink, backup: Mapping[str, PX4Param], names: list[str], opts: ProtocolOptions,
             progress: Progress | None) -> tuple[set[str], set[str]]:
    """Set ``names`` back, verify the echoes, then settle and read back: (the names verified back, the names
    the vehicle said it does not have)."""
    if not names:
        return set(), set()
    res = set_and_verify(link, [backup[n] for n in names], opts, opts.rollback_attempts, "rollback", progress,
                         stop_on_failure=False)
    restored = set(res.verified)
    # a delayed set of the push may land after its rollback was echoed: read back, set again what moved. A name
    # that does not answer the read-back is not confirmed
    for _ in range(3):
        moved, silent = settled_read_back(link, {n: backup[n] for n in restored}, opts, "rollback read-back",
                                          progress)
        restored.difference_update(silent)
        if not moved:
            break
        again = set_and_verify(link, [backup[n] for n in moved], opts, opts.rollback_attempts, "rollback",
                               progress, stop_on_failure=False)
        restored.difference_update(set(moved) - set(again.verified))
    else:
        moved, silent = settled_read_back(link, {n: backup[n] for n in restored}, opts, "rollback read-back",
                                          progress)
        restored.difference_update(moved + silent)
    return restored, set(res.unknown)


def rollback(link: MavLink, backup: Mapping[str, PX4Param], order: list[str], appeared: set[str],
             opts: ProtocolOptions, progress: Progress | None) -> RollbackReport:
    """Set every touched parameter back (latest stage first), verify the echoes, then settle and read back.

    Parameters that appeared during the push go first, each verified back before the rest: restoring their
    count (``CA_SV_TL_COUNT``) hides them, and a hidden parameter keeps its value, so one hidden before it was
    set back would stay changed unseen (found by the fault matrix: a lost set of CA_SV_TL0_TD, its count
    restored in the same window, reported "gone" with 270 kept). If one of them is not back, the rest are left
    as they are and the round fails (a later round, once the link answers, tries again)."""
    touched = [n for n in order if n in backup]
    first = [n for n in touched if n in appeared]
    restored, vanished = _restore(link, backup, first, opts, progress)  # vanished: hidden already (a reboot)
    if any(n not in restored and n not in vanished for n in first):
        return RollbackReport(tuple(n for n in order if n in restored), (),
                              tuple(n for n in touched if n not in restored))
    restored |= _restore(link, backup, [n for n in touched if n not in appeared], opts, progress)[0]
    # parameters that appeared during the push vanish again when their count is restored: set back first (or
    # hidden already), that is "as before" (gone); one still listed is checked at its backup value
    check = [n for n in touched if n not in restored or n in appeared]
    gone: list[str] = []
    failed: list[str] = []
    if check:
        found, _ = read_params(link, check, opts, attempts=opts.name_probe_attempts, what="rollback check",
                               progress=progress)
        for n in check:
            p = found.get(n)
            if p is None and n in appeared and (n in restored or n in vanished):
                restored.discard(n)
                gone.append(n)
            elif p is not None and p.same_value(backup[n]) and p.type is backup[n].type:
                restored.add(n)
            else:
                restored.discard(n)
                failed.append(n)
    return RollbackReport(tuple(n for n in order if n in restored), tuple(gone), tuple(failed))


def rollback_transaction(link: MavLink, backup: Mapping[str, PX4Param], order: list[str], appeared: set[str],
                         opts: ProtocolOptions,
                         progress: Progress | None) -> tuple[RollbackReport, str | None, bool]:
    """:func:`rollback` until every name is back, or until the vehicle has said nothing at all for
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
            rb = rollback(link, backup, order, appeared, ropts, progress)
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
