"""Verified upload of the keep-outs to a fleet: fence, rally points, the fence parameters.

After the missions (:mod:`.upload`), per vehicle and all vehicles at once, each vehicle's
keep-outs one task of the fleet's one I/O loop (:mod:`.link.loop`), beside the others, no
threads:

1. the fence (:func:`.fence.fence_items`, ``MAV_MISSION_TYPE_FENCE``) and then the rally
   points (``MAV_MISSION_TYPE_RALLY``), each by the same verified upload as the mission
   (:func:`.upload.verified_upload_task`: upload, download, compare with what the autopilot
   stores);
2. the fence parameters (:func:`.fence.fence_parameters`): each read, set where it differs,
   and checked back (the parameter protocol answers a PARAM_SET with the value now held).

A vehicle that is where the fence would be breached (it booted outside it, say) gets none
of it: ArduPlane would refuse to arm it, or take the fence action at once.

The mission goes first and is never touched here: a fence the vehicle refuses (too many
items, an unsupported item) fails this vehicle's keep-outs with the vehicle named and the
reason, and its verified mission stays as it is. The fence is enabled only once fence and
rally points are verified.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field

from .fence import (
    FenceAction,
    Geofence,
    breach_at,
    fence_items,
    fence_parameters,
    plan_violations,
    rally_items,
)
from .link import Link, LinkError, ParamRead, ParamSet, Run, WaitFor, shared_loop
from .mission import MISSION_TYPE_FENCE, MISSION_TYPE_RALLY, Autopilot, MissionItem
from .plan import Plan
from .upload import Progress, Task, UploadOptions, verified_upload_task


@dataclass
class KeepoutReport:
    """What happened to one vehicle's fence, rally points and fence parameters."""

    vehicle_id: int
    fence_items: int = 0
    rally_items: int = 0
    fence_verified: bool = False
    rally_verified: bool = False
    enabled: bool = False  # the fence parameters are set and checked back
    action: str | None = None
    parameters: dict[str, float] = field(default_factory=dict)  # as the vehicle holds them
    error: str | None = None
    seconds: float = 0.0

    @property
    def ok(self) -> bool:
        return self.error is None

    def status(self) -> str:
        """The report's "fence / rally" cell: items verified of each, or why it failed."""
        if self.error:
            return f"FAILED: {self.error}"
        return f"{self.fence_items} / {self.rally_items} ok"

    def on_breach(self) -> str:
        """The report's "on breach" cell: the fence action once enabled, else "off"."""
        return self.action if self.enabled and self.action else "off"

    def to_dict(self) -> dict:
        d = asdict(self)
        d["seconds"] = round(self.seconds, 4)
        return d


def set_parameters(link: Link, wanted: dict[str, float], options: UploadOptions) -> dict[str, float]:
    """Read each parameter, set those that differ, check them back; return what the vehicle
    holds. Raises :class:`LinkError` naming a parameter it lacks or would not take."""
    link.wait_vehicle()
    return link.loop.run_task(set_parameters_task(link, wanted, options))


def set_parameters_task(link: Link, wanted: dict[str, float], options: UploadOptions) -> Task:
    """:func:`set_parameters` as a task of the loop (the vehicle already identified)."""
    ident = link.identity
    assert ident is not None
    vid = ident.system_id
    bytewise = ident.autopilot is Autopilot.PX4  # PX4 encodes integer values bytewise
    read = ParamRead(tuple(wanted), vid, ident.component_id, options.param_timing, bytewise)
    yield Run(link, read)
    missing = [n for n in wanted if n not in read.values]
    if missing:
        raise LinkError(vid, f"the vehicle has no parameter {', '.join(missing)}: fence not enabled")
    held = dict(read.values)
    for name, value in wanted.items():
        if held[name] == value:
            continue
        op = ParamSet(name, value, vid, ident.component_id, read.types[name], options.param_timing, bytewise)
        outcome = yield Run(link, op)
        if not outcome.ok:
            raise LinkError(vid, f"{outcome.message}; fence not enabled")
        held[name] = op.kept if op.kept is not None else value
    return held


def upload_keepouts(
    link: Link,
    fence: Sequence[MissionItem],
    rally: Sequence[MissionItem],
    *,
    action: FenceAction = FenceAction.RTL,
    enable: bool = True,
    options: UploadOptions | None = None,
    progress: Progress | None = None,
    position_breach: Callable[[float, float], str | None] | None = None,
) -> KeepoutReport:
    """Fence, then rally points, then the fence parameters, for the vehicle on ``link``.

    ``position_breach(lat, lon)`` says why a vehicle there would breach the fence: one that
    does (it booted outside the area, say) gets nothing (ArduPlane would refuse to arm it,
    or take the fence action at once) and is reported. Never raises for a vehicle failure:
    the report carries the reason.
    """
    link.wait_vehicle()
    return link.loop.run_task(upload_keepouts_task(link, fence, rally, action=action, enable=enable,
                                                   options=options, progress=progress,
                                                   position_breach=position_breach))


def upload_keepouts_task(
    link: Link,
    fence: Sequence[MissionItem],
    rally: Sequence[MissionItem],
    *,
    action: FenceAction = FenceAction.RTL,
    enable: bool = True,
    options: UploadOptions | None = None,
    progress: Progress | None = None,
    position_breach: Callable[[float, float], str | None] | None = None,
) -> Task:
    """:func:`upload_keepouts` as a task of the loop (the vehicle already identified); returns
    the :class:`KeepoutReport`."""
    opts = options or UploadOptions()
    t0 = link.loop.now()
    ident = link.identity
    assert ident is not None
    vid = ident.system_id
    rep = KeepoutReport(vehicle_id=vid)

    def say(kind: str) -> Callable[[str, int, int], None] | None:
        if progress is None:
            return None
        return lambda phase, done, total: progress(vid, f"{kind} {phase}", done, total)

    try:
        pos = link.latest("GLOBAL_POSITION_INT")
        gps = link.latest("GPS_RAW_INT")
        # a position is known once the GPS has a 3D fix (a freshly booted ArduPlane reports one
        # thousands of km off before); a vehicle that sends no GPS_RAW_INT is taken at its word,
        # but for 0, 0 (no position yet)
        fixed = gps is None or gps[0].fix_type >= 3
        known = pos is not None and fixed and (pos[0].lat, pos[0].lon) != (0, 0)
        if fence and enable and position_breach is not None and known:
            why = position_breach(pos[0].lat / 1e7, pos[0].lon / 1e7)
            if why:
                why = yield from _lasting_breach(link, position_breach, why, say("fence"))
            if why:
                raise LinkError(vid, f"fence not uploaded: {why}")
        if fence:
            yield from verified_upload_task(link, fence, options=opts, progress=say("fence"),
                                            mission_type=MISSION_TYPE_FENCE)
            rep.fence_items, rep.fence_verified = len(fence), True
        if rally:
            yield from verified_upload_task(link, rally, options=opts, progress=say("rally"),
                                            mission_type=MISSION_TYPE_RALLY)
            rep.rally_items, rep.rally_verified = len(rally), True
        wanted = fence_parameters(ident.autopilot, action, enable=enable, rally=bool(rally)) if fence else {}
        if wanted:
            if progress:
                progress(vid, "fence params", 0, len(wanted))
            rep.parameters = yield from set_parameters_task(link, wanted, opts)
            rep.enabled, rep.action = enable, action.value
            if progress:
                progress(vid, "fence on" if enable else "fence off", len(wanted), len(wanted))
    except LinkError as err:
        rep.error = err.reason
    except Exception as err:  # noqa: BLE001 - one vehicle's bug must not sink the others
        rep.error = f"{type(err).__name__}: {err}"
    if rep.error and progress:
        progress(vid, "failed", 0, 1)
    rep.seconds = link.loop.now() - t0
    return rep


#: How long a breach by the reported position must last before a vehicle's fence is refused
#: (loop seconds): a freshly booted ArduPlane SITL reported, once in CI and with a 3D fix, a
#: position 3269 km off for a moment.
BREACH_SETTLE_S = 3.0


def _lasting_breach(link: Link, breach: Callable[[float, float], str | None], why: str,
                    progress: Callable[[str, int, int], None] | None) -> Task:
    """Wait up to :data:`BREACH_SETTLE_S` for a later position that does not breach; returns
    ``None`` when one came, else why the last one does."""
    if progress:
        progress("waits for a position inside", 0, 1)
    seen = [link.latest("GLOBAL_POSITION_INT")[1], why]  # the last position judged: when, why

    def inside() -> bool:
        pos = link.latest("GLOBAL_POSITION_INT")
        if pos[1] > seen[0]:  # a new position: judge it
            seen[0], seen[1] = pos[1], breach(pos[0].lat / 1e7, pos[0].lon / 1e7)
        return seen[1] is None

    came = yield WaitFor(inside, BREACH_SETTLE_S)
    return None if came else seen[1]


def upload_fleet_keepouts(
    plan: Plan,
    links: dict[int, Link],
    fence: Geofence,
    *,
    rally: bool = True,
    action: FenceAction = FenceAction.RTL,
    enable: bool = True,
    options: UploadOptions | None = None,
    progress: Progress | None = None,
) -> list[KeepoutReport]:
    """:func:`upload_keepouts` for every vehicle in ``links`` (vehicle id -> link), all at
    once; one report per vehicle, in the order of ``links``. A vehicle whose plan would
    touch the fence (:func:`.fence.plan_violations`: the fence, not the plan, would steer
    it) gets none, and its report says why; nothing is sent to it."""
    refused = plan_violations(plan, fence)
    f_items = fence_items(plan, fence)
    r_items = rally_items(plan, fence) if rally else ()
    origin = plan.scenario.origin

    def where(lat: float, lon: float) -> str | None:
        return breach_at(fence, origin, lat, lon)

    todo = {vid: link for vid, link in links.items() if vid not in refused}
    for link in todo.values():
        link.wait_vehicle()
    done = shared_loop(list(todo.values())).run_tasks([
        upload_keepouts_task(link, f_items, r_items, action=action, enable=enable, options=options,
                             progress=progress, position_breach=where) for link in todo.values()])
    reports = dict(zip(todo, done, strict=True))
    return [reports[vid] if vid in reports
            else KeepoutReport(vehicle_id=vid, error=f"fence not uploaded: {refused[vid]}") for vid in links]
