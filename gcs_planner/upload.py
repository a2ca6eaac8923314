"""Verified upload of a whole plan to a fleet, all vehicles at once.

Per vehicle, as one task of the fleet's I/O loop (:mod:`.link.loop`: a generator that
yields each operation and is resumed with its outcome; all vehicles' tasks run together in
the loop, on its one clock):

1. wait (bounded) until the vehicle has finished booting;
2. read its airspeed limits (``AIRSPEED_MIN`` / ``AIRSPEED_MAX``, or the older ArduPlane
   ``ARSPD_FBW_*``, or PX4's ``FW_AIRSPD_*``) where it has them, and refuse a plan whose
   commanded airspeeds fall outside, naming the vehicle and the limits; on PX4 also read
   ``MIS_TKO_LAND_REQ`` and refuse a mission PX4 would refuse to start (ours end in a loiter,
   without a landing), saying how to allow it: ``allow_no_landing`` sets the parameter to 0,
   reads it back and the report says so (never silently);
3. build its mission items for its autopilot's conventions (HEARTBEAT) and whether it is
   on the ground (takeoff item);
4. upload; a refusal while the vehicle is booting (MAV_MISSION_NO_SPACE, ERROR, DENIED)
   is retried once it is ready, not reported; so is an OPERATION_CANCELLED that comes before
   the vehicle asked for any item (the cancel of an upload abandoned in a dropout);
5. download and compare item by item: "uploaded" means verified.

A vehicle that fails is reported with its id and reason while the others complete. On an
autopilot that overwrites in place (ArduPilot) a failed upload leaves the stored mission
invalid: the report says so, the ground station tries to clear it, and nothing here or
later starts a mission that did not verify.
"""

from __future__ import annotations

from collections.abc import Callable, Generator, Sequence
from dataclasses import dataclass, field, fields
from typing import Any

from .link import (
    Clear,
    Download,
    Link,
    LinkError,
    ParamRead,
    ParamSet,
    Result,
    Run,
    Timing,
    Upload,
    WaitFor,
    shared_loop,
)
from .link.transfer import RETRY_WHEN_READY, TYPE_NAME, mavlink
from .mission import (
    Autopilot,
    MissionItem,
    VehicleMission,
    mission_differences,
    speeds_outside,
    vehicle_mission,
)
from .plan import Plan

MAV_MISSION_OPERATION_CANCELLED = mavlink.MAV_MISSION_OPERATION_CANCELLED
#: Seconds to wait before looking again at an atomic autopilot's mission whose count did not
#: match right after an accepted upload.
ATOMIC_SETTLE_S = 1.0
#: PX4 answers a MISSION_COUNT with MAV_MISSION_ERROR while its mission manager is busy with
#: another transfer (a list it is still sending: another ground station's download, or one
#: whose last ACK it missed) until its protocol timeout, 5 s of its clock without a message
#: (seen in CI under load). Such a refusal, before any item was asked for, is tried again after
#: this long (wall seconds: at least PX4's 5 s at any SIH speedup).
PX4_BUSY_WAIT_S = 5.5
MISSION = mavlink.MAV_MISSION_TYPE_MISSION

#: progress(vehicle_id, phase, done, total); phases: ready, limits, upload, verify, verified, failed
Progress = Callable[[int, str, int, int], None]

AIRSPEED_PARAMS: dict[Autopilot, tuple[tuple[str, str], ...]] = {
    Autopilot.ARDUPILOT: (("AIRSPEED_MIN", "AIRSPEED_MAX"), ("ARSPD_FBW_MIN", "ARSPD_FBW_MAX")),
    Autopilot.PX4: (("FW_AIRSPD_MIN", "FW_AIRSPD_MAX"),),
    Autopilot.GENERIC: (("AIRSPEED_MIN", "AIRSPEED_MAX"),),
}


@dataclass(frozen=True)
class UploadOptions:
    """Knobs of the verified upload; the defaults are the documented ones."""

    timing: Timing = field(default_factory=Timing)
    param_timing: Timing = field(default_factory=lambda: Timing(answer_timeout_s=1.0, retries=2))
    check_airspeed: bool = True
    ready_timeout_s: float = 60.0  # how long a booting vehicle may take to become ready
    attempts: int = 3  # uploads refused while booting are retried up to this many times
    wind_en: tuple[float, float] | None = None  # overrides the plan's wind for the per-leg airspeeds
    allow_no_landing: bool = False  # PX4: set MIS_TKO_LAND_REQ to 0 where it would refuse our missions


@dataclass
class VehicleReport:
    """What happened to one vehicle's mission."""

    vehicle_id: int
    url: str
    target_id: int | None = None
    autopilot: str | None = None
    items: int = 0
    speed_mps: float | None = None
    airspeeds_mps: list[float] = field(default_factory=list)
    tot_s: float | None = None
    speed_seq: int | None = None
    verified: bool = False
    error: str | None = None
    mission_invalid: bool = False
    airspeed_limits: list[float | None] = field(default_factory=lambda: [None, None])
    seconds: float = 0.0
    resends: int = 0
    #: parameters the ground station changed on the vehicle (asked for): name -> [old, new]
    changed_params: dict[str, list[float]] = field(default_factory=dict)

    #: the mission as uploaded (for the flight: where its hold and speed items are)
    mission: VehicleMission | None = field(default=None, repr=False, compare=False)

    def to_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "mission"}
        d["airspeed_limits"] = list(self.airspeed_limits)
        d["changed_params"] = {k: list(v) for k, v in self.changed_params.items()}
        for k in ("speed_mps", "tot_s", "seconds"):
            if d[k] is not None:
                d[k] = round(d[k], 4)
        d["airspeeds_mps"] = [round(a, 4) for a in self.airspeeds_mps]
        return d


#: A task of the I/O loop (see :mod:`.link.loop`) that returns ``T``.
Task = Generator[Any, Any, Any]


def bytewise_params(autopilot: Autopilot) -> bool:
    """Whether the autopilot sends integer parameters bytewise (PX4) rather than C-cast."""
    return autopilot is Autopilot.PX4


def read_airspeed_limits(
    link: Link, timing: Timing | None = None
) -> tuple[float | None, float | None, str]:
    """The vehicle's (min, max) airspeed parameters, ``None`` where it has none, and their names."""
    link.wait_vehicle()
    return link.loop.run_task(airspeed_limits_task(link, timing))


def airspeed_limits_task(link: Link, timing: Timing | None = None) -> Task:
    """:func:`read_airspeed_limits` as a task of the loop."""
    ident = link.identity
    assert ident is not None
    pairs = AIRSPEED_PARAMS[ident.autopilot]
    for lo_name, hi_name in pairs:
        op = ParamRead((lo_name, hi_name), ident.system_id, ident.component_id, timing,
                       bytewise=bytewise_params(ident.autopilot))
        yield Run(link, op)
        if op.values:
            return op.values.get(lo_name), op.values.get(hi_name), f"{lo_name} / {hi_name}"
    return None, None, f"{pairs[0][0]} / {pairs[0][1]}"


def check_limits(mission: VehicleMission, lo: float | None, hi: float | None, names: str) -> None:
    """Refuse a mission whose airspeeds ArduPlane would silently ignore."""
    bad = speeds_outside(mission, lo, hi)
    if bad:
        lo_s = "-" if lo is None else f"{lo:g}"
        hi_s = "-" if hi is None else f"{hi:g}"
        raise LinkError(mission.vehicle_id,
                        f"planned airspeed {bad[0]:.2f} m/s is outside the vehicle's limits "
                        f"[{lo_s}, {hi_s}] m/s ({names}); mission not uploaded")


#: PX4's rule for a mission's takeoff and landing (``MIS_TKO_LAND_REQ``, Int32).
PX4_LANDING_PARAM = "MIS_TKO_LAND_REQ"
PX4_LANDING_RULES = {0: "no requirements", 1: "require a takeoff", 2: "require a landing",
                     3: "require a takeoff and a landing",
                     4: "require both a takeoff and a landing, or neither",
                     5: "as 4 when landed; in the air, require a landing"}


def px4_start_refusal(rule: int, has_takeoff: bool, has_landing: bool, landed: bool) -> str | None:
    """Why PX4 would refuse to start a mission under ``MIS_TKO_LAND_REQ = rule``, or ``None``.

    PX4 v1.15's feasibility check (navigator ``FeasibilityChecker::checkTakeoffLandAvailable``):
    the upload is accepted, but the mission is marked invalid and neither arming in mission
    mode nor starting it is allowed. Pure.
    """
    if rule == 5:
        rule = 4 if landed else 2
    if rule in (1, 3) and not has_takeoff:
        return "PX4 requires a takeoff in every mission"
    if rule in (2, 3) and not has_landing:
        return "PX4 requires a landing in every mission"
    if rule == 4 and has_takeoff != has_landing:
        return ("PX4 requires a mission with a takeoff to end in a landing" if has_takeoff
                else "PX4 requires a mission with a landing to start with a takeoff")
    return None


def check_px4_start(link: Link, mission: VehicleMission, opts: UploadOptions,
                    rep: VehicleReport) -> Task:
    """Refuse (``LinkError``) a mission PX4 would not start, unless ``opts.allow_no_landing``:
    then set ``MIS_TKO_LAND_REQ`` to 0, check the vehicle reports it, record it in ``rep``.

    A task of the I/O loop; returns whether the parameter was changed: PX4 judges a mission when it changes (not when
    a parameter does), so the caller clears the stored one before uploading.
    """
    ident = link.identity
    assert ident is not None
    read = ParamRead((PX4_LANDING_PARAM,), ident.system_id, ident.component_id, opts.param_timing,
                     bytewise=True)
    yield Run(link, read)
    rule = read.values.get(PX4_LANDING_PARAM)
    if rule is None:
        return False
    has_takeoff = any(it.command == mavlink.MAV_CMD_NAV_TAKEOFF for it in mission.items)
    has_landing = any(it.command == mavlink.MAV_CMD_NAV_LAND for it in mission.items)
    why = px4_start_refusal(int(rule), has_takeoff, has_landing, link.on_ground)
    if why is None:
        return False
    setting = f"{PX4_LANDING_PARAM} = {rule:g}: {PX4_LANDING_RULES.get(int(rule), 'unknown')}"
    if not opts.allow_no_landing:
        raise LinkError(ident.system_id,
                        f"{why} ({setting}) and would refuse to start this one, which ends in a loiter; "
                        f"mission not uploaded. Allow it with --allow-no-landing (sets {PX4_LANDING_PARAM} "
                        "to 0, no requirement) or set the parameter yourself")
    op = ParamSet(PX4_LANDING_PARAM, 0, ident.system_id, ident.component_id,
                  param_type=read.types[PX4_LANDING_PARAM], bytewise=True)
    out = yield Run(link, op)
    if not out.ok:
        raise LinkError(ident.system_id, f"could not set {PX4_LANDING_PARAM} to 0 ({out.message}); "
                        "mission not uploaded")
    rep.changed_params[PX4_LANDING_PARAM] = [float(rule), float(op.kept if op.kept is not None else 0)]
    return True


def verified_upload(
    link: Link,
    items: Sequence[MissionItem],
    *,
    options: UploadOptions | None = None,
    progress: Callable[[str, int, int], None] | None = None,
    mission_type: int = MISSION,
) -> int:
    """Upload ``items`` to the vehicle on ``link``, download them back and compare.

    ``mission_type`` says what they are: the mission, the fence or the rally points
    (:mod:`.fence`), each judged by what the autopilot stores. Returns the number of
    re-sent messages. Raises :class:`LinkError` (vehicle id and reason) when the upload
    fails or the vehicle holds something else afterwards.
    """
    link.wait_vehicle()
    return link.loop.run_task(verified_upload_task(link, items, options=options, progress=progress,
                                                   mission_type=mission_type))


def verified_upload_task(
    link: Link,
    items: Sequence[MissionItem],
    *,
    options: UploadOptions | None = None,
    progress: Callable[[str, int, int], None] | None = None,
    mission_type: int = MISSION,
) -> Task:
    """:func:`verified_upload` as a task of the loop (the vehicle already identified)."""
    opts = options or UploadOptions()
    ident = link.identity
    assert ident is not None
    vid = ident.system_id
    report = progress or (lambda phase, done, total: None)
    resends = 0

    def wait_ready() -> Task:
        if link.booting:
            report("ready", 0, 1)
            if not (yield WaitFor(lambda: not link.booting or link.closed, opts.ready_timeout_s)) or link.booting:
                raise LinkError(vid, f"still booting after {opts.ready_timeout_s:g} s; mission not uploaded")

    yield from wait_ready()
    up, outcome = None, None
    timed_out_once = False
    for attempt in range(opts.attempts):
        was_booting = link.booting
        up = Upload(items, vid, ident.component_id, opts.timing, mission_type)
        outcome = yield Run(link, up, on_progress=lambda d, t: report("upload", d, t))
        resends += up.resends
        if (outcome.result is Result.REJECTED and outcome.ack in RETRY_WHEN_READY
                and (was_booting or link.booting) and attempt + 1 < opts.attempts):
            yield from wait_ready()
            continue
        if (outcome.result is Result.REJECTED and outcome.ack == mavlink.MAV_MISSION_ERROR
                and ident.autopilot is Autopilot.PX4 and up.highest_requested < 0
                and attempt + 1 < opts.attempts):
            report("busy", 0, 1)
            yield WaitFor(lambda: link.closed, PX4_BUSY_WAIT_S)
            continue
        if (outcome.result is Result.TIMEOUT and up.highest_requested < 0 and not timed_out_once
                and _heard(link) and attempt + 1 < opts.attempts):
            # every MISSION_COUNT, or every answer, lost while the vehicle is still heard:
            # at 20 % loss each way six tries all fail once in 500 transfers. Once more.
            timed_out_once = True
            continue
        if (outcome.result is Result.REJECTED and outcome.ack == MAV_MISSION_OPERATION_CANCELLED
                and up.highest_requested < 0 and attempt + 1 < opts.attempts):
            # a vehicle back from a dropout cancels the upload it abandoned, and that ACK can
            # land on our new MISSION_COUNT before its first request: not a refusal of this one
            continue
        break
    assert up is not None and outcome is not None
    if not outcome.ok and not up.all_sent:
        yield from _fail(link, vid, ident.autopilot, outcome.message, opts, mission_type, interrupted=True)
    def download() -> Task:
        """The verifying download: (the operation, its outcome)."""
        nonlocal resends
        down = Download(vid, ident.component_id, opts.timing, mission_type)
        got = yield Run(link, down, on_progress=lambda d, t: report("verify", d, t))
        resends += down.resends
        return down, got

    # verify (also when the final ACK was lost after every item went out)
    down, got = yield from download()
    if got.result is Result.TIMEOUT and not down.items and _heard(link):
        # the request list, or its every answer, lost on a live link (as above): once more
        down, got = yield from download()
    if not got.ok:
        why = f"uploaded but not verified: {got.message}"
        if not outcome.ok:
            why = f"{outcome.message}; then {got.message}"
        yield from _fail(link, vid, ident.autopilot, why, opts, mission_type)
    if (outcome.ok and not ident.autopilot.in_place and len(down.items) != len(items)
            and mission_type == MISSION):
        # PX4 swaps the new mission in once the upload completes (its dataman, asynchronously):
        # a download asked for at once once still showed the old one (0 items after a clear,
        # in CI on a loaded machine). Look again, once, a moment later.
        yield WaitFor(lambda: False, ATOMIC_SETTLE_S)
        down, got = yield from download()
        if not got.ok:
            yield from _fail(link, vid, ident.autopilot, f"uploaded but not verified: {got.message}",
                             opts, mission_type)
    diff = mission_differences(items, down.items, ident.autopilot)
    if diff:
        more = f" (and {len(diff) - 1} more differences)" if len(diff) > 1 else ""
        why = f"verification failed: {diff[0]}{more}"
        if not outcome.ok:
            why = f"{outcome.message}; {why}"
        yield from _fail(link, vid, ident.autopilot, why, opts, mission_type)
    report("verified", len(items), len(items))
    return resends


#: A vehicle whose HEARTBEAT came this recently is still there (seconds).
HEARD_S = 3.0


def _heard(link: Link) -> bool:
    """The vehicle still talks on ``link`` and nothing says it ignores us (a signing
    mismatch): a transfer that went silent met loss, not a vehicle gone or deaf to us,
    which another try would only make slower to report."""
    age = link.heartbeat_age_s
    return not link.closed and age is not None and age < HEARD_S and link.signing_hint() is None


def _fail(link: Link, vid: int, autopilot: Autopilot, why: str, opts: UploadOptions,
          mission_type: int = MISSION, interrupted: bool = False) -> Task:
    """Raise the failure; on an in-place autopilot say the mission is invalid, try to clear it;
    on an atomic one whose upload was ``interrupted``, say it keeps its previous mission.

    ArduPilot writes a fence only once the upload completes (the old one stays), but
    overwrites rally points in place like the mission: those are cleared too.
    """
    if autopilot.in_place and mission_type != mavlink.MAV_MISSION_TYPE_FENCE:
        ident = link.identity
        assert ident is not None
        # bounded: a vehicle that stopped answering is not waited for another 9 s
        brief = Timing(answer_timeout_s=opts.timing.answer_timeout_s, retries=1)
        cleared = (yield Run(link, Clear(vid, ident.component_id, brief, mission_type))).ok
        fate = "it was cleared" if cleared else "it could not be cleared"
        if mission_type != MISSION:
            raise LinkError(vid, f"{why}; the vehicle's {TYPE_NAME.get(mission_type, 'plan')}s are now "
                            f"invalid (ArduPilot overwrites in place, {fate})")
        why += (f"; the vehicle's mission is now invalid (ArduPilot overwrites in place, {fate}): "
                "do not start it")
        raise MissionInvalidError(vid, why)
    if interrupted:
        why += ("; the vehicle keeps its previous mission (PX4 replaces a mission only once its "
                "upload completes)")
    raise LinkError(vid, why)


class MissionInvalidError(LinkError):
    """A failed upload that has left the vehicle's stored mission invalid (in-place upload)."""


def upload_vehicle(
    plan: Plan,
    link: Link,
    *,
    options: UploadOptions | None = None,
    progress: Progress | None = None,
) -> tuple[VehicleReport, VehicleMission | None]:
    """Plan -> items -> limits check -> verified upload, for the vehicle on ``link``.

    Never raises for a vehicle failure: the report carries the reason.
    """
    link.wait_vehicle()
    return link.loop.run_task(upload_vehicle_task(plan, link, options=options, progress=progress))


def upload_vehicle_task(
    plan: Plan,
    link: Link,
    *,
    options: UploadOptions | None = None,
    progress: Progress | None = None,
) -> Task:
    """:func:`upload_vehicle` as a task of the loop (the vehicle already identified)."""
    opts = options or UploadOptions()
    t0 = link.loop.now()
    ident = link.identity
    assert ident is not None
    vid = ident.system_id
    rep = VehicleReport(vehicle_id=vid, url=link.url, autopilot=ident.autopilot.value)
    say = (lambda phase, done, total: progress(vid, phase, done, total)) if progress else None
    mission = None
    try:
        if opts.check_airspeed:
            if say:
                say("limits", 0, 1)
            lo, hi, names = yield from airspeed_limits_task(link, opts.param_timing)
            rep.airspeed_limits = [lo, hi]
        mission = vehicle_mission(plan, vid, ident.autopilot, on_ground=link.on_ground, wind_en=opts.wind_en)
        rep.target_id, rep.items, rep.speed_mps = mission.target_id, mission.count, mission.speed_mps
        rep.tot_s, rep.speed_seq = mission.tot_s, mission.speed_seq
        rep.airspeeds_mps = list(mission.airspeeds_mps)
        if opts.check_airspeed:
            check_limits(mission, rep.airspeed_limits[0], rep.airspeed_limits[1], names)
        if ident.autopilot is Autopilot.PX4 and (yield from check_px4_start(link, mission, opts, rep)):
            # PX4 re-judges a mission only when it changes: an identical one already stored
            # would keep the verdict of the old rule
            yield Run(link, Clear(vid, ident.component_id, opts.timing))
        rep.resends = yield from verified_upload_task(link, mission.items, options=opts, progress=say)
        rep.verified = True
    except MissionInvalidError as err:
        rep.error, rep.mission_invalid = err.reason, True
    except LinkError as err:
        rep.error = err.reason
    except Exception as err:  # noqa: BLE001 - one vehicle's bug must not sink the others
        rep.error = f"{type(err).__name__}: {err}"
    if rep.error and say:
        say("failed", 0, 1)
    rep.seconds = link.loop.now() - t0
    rep.mission = mission
    return rep, mission


def match_links(plan: Plan, links: Sequence[Link]) -> dict[int, Link]:
    """Pair every assigned vehicle of the plan with the link that reaches its system id.

    Raises :class:`LinkError` for a plan vehicle that no link reaches, or two links that
    reach the same system id.
    """
    by_id: dict[int, Link] = {}
    for link in links:
        vid = link.wait_vehicle().system_id
        if vid in by_id:
            raise LinkError(vid, f"both {by_id[vid].url} and {link.url} reach system id {vid}: "
                            "one link per vehicle")
        by_id[vid] = link
    for vp in plan.assigned:
        if vp.id not in by_id:
            reached = ", ".join(str(i) for i in sorted(by_id)) or "none"
            raise LinkError(vp.id, f"no link reaches system id {vp.id} (the links reach: {reached})")
    return {vp.id: by_id[vp.id] for vp in plan.assigned}


def upload_plan(
    plan: Plan,
    links: Sequence[Link],
    *,
    options: UploadOptions | None = None,
    progress: Progress | None = None,
) -> list[VehicleReport]:
    """Upload and verify every assigned vehicle's mission, all at once (one task per vehicle
    in the links' one loop).

    Returns one report per assigned vehicle (in plan order); failures are in
    ``report.error``. Use :func:`raise_for_failures` to turn them into a :class:`LinkError`.
    """
    pairs = match_links(plan, links)
    loop = shared_loop(list(pairs.values()))
    done = loop.run_tasks([upload_vehicle_task(plan, link, options=options, progress=progress)
                           for link in pairs.values()])
    return [rep for rep, _ in done]


def raise_for_failures(reports: Sequence[VehicleReport]) -> None:
    """Raise :class:`LinkError` for the first vehicle that did not verify."""
    for r in reports:
        if not r.verified:
            raise LinkError(r.vehicle_id, r.error or "not verified")
