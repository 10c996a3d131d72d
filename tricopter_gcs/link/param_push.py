"""A parameter push as a transaction: plan against the vehicle's values, back up, apply in stages, verify, and
roll back on any failure (:func:`push`).

* Types always come from the vehicle (read first): PX4 ignores a PARAM_SET of another type.
* Parameters can appear after others change (``CA_ROTOR<i>_*`` after ``CA_ROTOR_COUNT``): after each stage the
  missing names are asked for again (by name, then by re-listing) and the ones now there are the next stage.
* A failed verification, a lost link or an interruption (``ProtocolOptions.cancel``) after the first PARAM_SET
  all end the same way: :class:`_Push` raises or meets the exception, and :func:`push` rolls back once
  (:func:`~tricopter_gcs.link.param_rollback.rollback_transaction`) and reports.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping

from tricopter_gcs.errors import InputError, LinkError, VerificationError
from tricopter_gcs.link.commands import reboot_and_wait
from tricopter_gcs.link.param_options import DEFAULT_OPTIONS, Interrupted, Progress, ProtocolOptions
from tricopter_gcs.link.param_pull import pull, read_params
from tricopter_gcs.link.param_rollback import RollbackReport, rollback_transaction
from tricopter_gcs.link.param_set import SetResult, set_and_verify, settled_mismatches
from tricopter_gcs.px4.params import PX4Param, ParamSet, UploadPlan, plan_upload

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from tricopter_gcs.link.protocol import MavLink

__all__ = ["push", "PushReport", "VehicleArmedError", "UnknownNamesError"]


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


def push(
    link: MavLink,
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
    if link.armed and not force and not dry_run:
        raise VehicleArmedError(f"vehicle {link.target_system} is armed: refusing to change parameters "
                                "(disarm, or use --force)")
    want = ParamSet(desired.values()) if not isinstance(desired, ParamSet) else desired
    warnings: list[str] = []
    plan, plan_clean = _plan(link, want, opts, progress, reboot_required, known_name, skip_unknown, warnings)
    tx = _Push(link, plan, opts, progress, backup, reboot_required, warnings, t0)
    if dry_run:
        return tx.report("dry_run")
    if not plan.changes:
        if plan.not_on_vehicle:
            warnings.append(f"{len(plan.not_on_vehicle)} parameter(s) not on the vehicle")
        return tx.report("nothing_to_do")
    try:
        return tx.run(reboot, plan_clean)
    except _RollBack as exc:
        cause = exc
    except Interrupted as exc:
        if not tx.order:
            raise  # nothing was sent: the vehicle is as it was
        cause = _RollBack(interrupted=str(exc.reason), interrupted_phase=tx.phase)
    except LinkError as exc:
        if not tx.order:
            raise
        cause = _RollBack(link_lost=str(exc), interrupted_phase=tx.phase)
    return tx.rolled_back(cause)


def _plan(link: MavLink, want: ParamSet, opts: ProtocolOptions, progress: Progress | None,
          reboot_required: Callable[[str], bool] | Iterable[str], known_name: Callable[[str], bool] | None,
          skip_unknown: bool, warnings: list[str]) -> tuple[UploadPlan, bool]:
    """Read the vehicle's values of ``want`` and plan the upload: (the plan, whether the link lost nothing while
    reading). Raises UnknownNamesError and InputError (type conflicts) before anything is sent."""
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
    return plan, bool(st.get("clean"))


class _RollBack(Exception):
    """The push must be rolled back: the names that failed verification and extra fields of its report."""

    def __init__(self, failed: Iterable[str] = (), **fields: Any) -> None:
        super().__init__(", ".join(failed))
        self.failed = list(failed)
        self.fields = fields


class _Push:
    """The state of one push after its plan: what was touched (``order``, before each PARAM_SET goes out, so
    that an interruption anywhere rolls back all of it), the backup values, the stages, and the report."""

    def __init__(self, link: MavLink, plan: UploadPlan, opts: ProtocolOptions, progress: Progress | None,
                 backup: Callable[[ParamSet], Any] | None, reboot_required: Callable[[str], bool] | Iterable[str],
                 warnings: list[str], t0: float) -> None:
        self.link, self.plan, self.opts, self.progress = link, plan, opts, progress
        self.backup, self.reboot_required, self.warnings, self.t0 = backup, reboot_required, warnings, t0
        self.backup_values: dict[str, PX4Param] = {}
        self.backup_result: Any = None  # what ``backup`` returned last (the CLI: the backup file)
        self.order: list[str] = []  # names in the order they were touched (for a rollback, latest first)
        self.appeared: set[str] = set()
        self.verified: list[str] = []
        self.stages: list[UploadPlan] = []
        self.remaining = {p.name: p for p in plan.not_on_vehicle}
        self.mismatches: dict[str, Any] = {}
        self.n_sent = self.n_retries = 0
        self.phase = "plan"

    def run(self, reboot: bool, plan_clean: bool) -> PushReport:
        """Apply the stages, reboot if asked and needed, verify; raises :class:`_RollBack` on a mismatch."""
        stage_plan: UploadPlan | None = self.plan
        last: SetResult | None = None
        for stage in range(self.opts.max_stages + 1):
            if stage_plan.changes:
                last = self._apply(stage_plan)
            if not self.remaining or stage == self.opts.max_stages or not stage_plan.changes:
                break
            stage_plan = self._next_stage(last, plan_clean)
            if stage_plan is None:
                break
        self.phase = "verify"
        rebooted = bool(reboot and self._reboot_required())
        if rebooted:
            reboot_and_wait(self.link, self.opts)
            targets = {c.name: c.target_param for s in self.stages for c in s.changes}
            found, _ = read_params(self.link, targets.keys(), self.opts, what="verify after reboot")
            bad = [n for n, p in targets.items() if n not in found or not found[n].same_value(p)]
            if bad:
                raise self._mismatch(bad, targets, found, rebooted=True, verified_after_reboot=False)
        else:
            # a delayed set may still land after its echo was verified: settle, read everything back once more
            final = {c.name: c.target_param for s in self.stages for c in s.changes if c.name in set(self.verified)}
            moved = settled_mismatches(self.link, final, self.opts)
            if moved:
                raise self._mismatch(moved, final, note="changed after its echo")
        if self.remaining:
            self.warnings.append(f"{len(self.remaining)} parameter(s) not on the vehicle, not set: "
                                 f"{', '.join(sorted(self.remaining)[:8])}")
        return self.report("done", **self._applied(), verified=tuple(self.verified), rebooted=rebooted,
                           verified_after_reboot=True if rebooted else None)

    def _apply(self, stage_plan: UploadPlan) -> SetResult:
        """Back up and set one stage; raises :class:`_RollBack` when a set fails."""
        self.stages.append(stage_plan)
        for c in stage_plan.changes:
            self.backup_values.setdefault(c.name, c.current_param)
        if self.backup is not None:
            self.backup_result = self.backup(ParamSet(self.backup_values[n] for n in sorted(self.backup_values)))
        targets = [c.target_param for c in stage_plan.changes]
        self.phase = "apply"
        # every name of the stage counts as touched while its PARAM_SETs go out (an interruption rolls them all
        # back); once the stage returns, only those actually sent
        n_before = len(self.order)
        self.order.extend(t.name for t in targets if t.name not in self.order)
        res = set_and_verify(self.link, targets, self.opts, self.opts.set_attempts, "push", self.progress,
                             stop_on_failure=True)
        sent = set(res.attempted)
        self.order[n_before:] = [n for n in self.order[n_before:] if n in sent]
        self.n_sent += res.n_sent
        self.n_retries += res.n_retries
        self.verified.extend(res.verified)
        failed = list(res.failed) + list(res.unknown)
        if failed:
            raise self._mismatch(failed, {t.name: t for t in targets}, res.last_seen)
        return res

    def _next_stage(self, last: SetResult | None, plan_clean: bool) -> UploadPlan | None:
        """The plan for the missing parameters that exist now (CA_* after CA_ROTOR_COUNT), None if none do. They
        are first asked for by name (cheap; also recovers a name whose read replies were all lost), and only on
        a link that lost something is the whole list pulled for the rest."""
        pst: dict = {}
        n_retries = last.n_retries if last is not None else 0
        probed, _ = read_params(self.link, self.remaining.keys(), self.opts, attempts=self.opts.name_probe_attempts,
                                what="re-read missing", probe=True, stats=pst,
                                known_clean=plan_clean and n_retries == 0)
        listed = probed
        link_clean = n_retries == 0 and bool(pst.get("clean"))
        if len(probed) < len(self.remaining) and not link_clean:
            listed = pull(self.link, self.opts, progress=None).params
        now_there = {n: p for n, p in self.remaining.items() if n in listed}
        if not now_there:
            return None
        self.appeared.update(now_there)
        for n in now_there:
            del self.remaining[n]
        stage_plan = plan_upload(ParamSet(now_there.values()), listed, self.reboot_required)
        if stage_plan.type_conflicts:
            for d, v in stage_plan.type_conflicts:
                self.warnings.append(f"{d.name}: value {d.value!r} does not fit the vehicle's type {v.type.name}; "
                                     "not set")
                self.remaining[d.name] = d  # reported with the parameters that were not set
            stage_plan = UploadPlan(stage_plan.changes, stage_plan.unchanged, (), (), stage_plan.converted)
        return stage_plan

    def _reboot_required(self) -> tuple[str, ...]:
        return tuple(n for s in self.stages for n in s.reboot_required)

    def _mismatch(self, names: list[str], targets: Mapping[str, PX4Param],
                  seen: Mapping[str, PX4Param] | None = None, note: str | None = None, **fields: Any) -> _RollBack:
        """Record what the vehicle has for each of ``names`` (``seen``, or ``note``) against its target."""
        for n in names:
            p = None if seen is None else seen.get(n)
            self.mismatches[n] = {"target": targets[n].value,
                                  "vehicle": note if note is not None else None if p is None else p.value}
        return _RollBack(names, **fields)

    def _applied(self) -> dict[str, Any]:
        """The report fields of a push that got past its plan."""
        return dict(stages=tuple(self.stages), unknown=tuple(sorted(self.remaining)),
                    appeared=tuple(sorted(self.appeared)), backup=self.backup_result, n_sets_sent=self.n_sent,
                    n_retries=self.n_retries, reboot_required=self._reboot_required(), mismatches=self.mismatches)

    def rolled_back(self, cause: _RollBack) -> PushReport:
        """Roll everything touched back (latest first) and report why (``cause``) and how it went."""
        rb, why, abandoned = rollback_transaction(self.link, self.backup_values, list(reversed(self.order)),
                                                  self.appeared, self.opts, self.progress)
        status = "rolled_back" if rb.ok else "rollback_abandoned" if abandoned else "rollback_failed"
        failed = set(cause.failed)
        fields = {**self._applied(), "verified": tuple(n for n in self.verified if n not in failed),
                  "failed": tuple(cause.failed), "rollback": rb, "rollback_stopped": why, **cause.fields}
        return self.report(status, **fields)

    def report(self, status: str, **kw: Any) -> PushReport:
        """A :class:`PushReport`: nothing applied unless ``kw`` says otherwise."""
        base = dict(status=status, plan=self.plan, stages=(), verified=(), failed=(),
                    unknown=tuple(p.name for p in self.plan.not_on_vehicle), appeared=(),
                    reboot_required=self.plan.reboot_required, rebooted=False, verified_after_reboot=None,
                    rollback=None, backup=None, n_sets_sent=0, n_retries=0, duration_s=time.monotonic() - self.t0,
                    warnings=tuple(self.warnings))
        base.update(kw)
        return PushReport(**base)
