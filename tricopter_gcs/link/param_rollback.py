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


def rollback(link: MavLink, backup: Mapping[str, PX4Param], order: list[str], appeared: set[str],
             opts: ProtocolOptions, progress: Progress | None) -> RollbackReport:
    """Set every touched parameter back (latest stage first), verify the echoes, then settle and read back."""
    targets = [backup[n] for n in order if n in backup]
    res = set_and_verify(link, targets, opts, opts.rollback_attempts, "rollback", progress, stop_on_failure=False)
    restored = set(res.verified)
    # a delayed set of the push may land after its rollback was echoed: read back, set again what moved. A name
    # that does not answer the read-back is not confirmed: it is checked below with the others not restored
    # (an appeared parameter that vanished when its count was set back is gone, not restored)
    for _ in range(3):
        moved, silent = settled_read_back(link, {n: backup[n] for n in restored}, opts, "rollback read-back")
        restored.difference_update(silent)
        if not moved:
            break
        again = set_and_verify(link, [backup[n] for n in moved], opts, opts.rollback_attempts, "rollback",
                               progress, stop_on_failure=False)
        restored.difference_update(set(moved) - set(again.verified))
    else:
        moved, silent = settled_read_back(link, {n: backup[n] for n in restored}, opts, "rollback read-back")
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
