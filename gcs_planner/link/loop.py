"""The ground station's one I/O loop: it owns the links, the clock, and drives every machine.

Everything that talks to vehicles is a machine fed by this loop, in the thread that drives
it: the transfers and commands (one :class:`~.transfer.Operation` at a time per link), the
upload orchestration (tasks: generators that yield :class:`Run` or :class:`WaitFor` and
are resumed with the outcome), and the flight (:class:`Machine`: ``on_message(vehicle,
msg, now)`` / ``poll(now)`` returning ``(vehicle, message)`` pairs to send). Nothing runs
in a background thread, so no state is shared between threads and no lock guards a
machine; an exception in a machine is not caught here: it ends the loop's caller with it.

One clock: :class:`RealTime` (``time.monotonic`` and ``select`` on the sockets) for real
links, or any :class:`World` with ``now()`` and ``wait(links, timeout_s)``: the test
harness's simulated world moves a mock fleet forward in ``wait``, so a whole flight runs
in one process on simulated time. Every ``timeout_s`` here is in the loop's clock.

A caller drives the loop by blocking in :meth:`Loop.run_until`, :meth:`Loop.run_task`,
:meth:`Loop.run_tasks` or :meth:`Loop.drive`; between such calls nothing is read or sent.
If two threads drive the same loop (a script that uses links from threads), one step
runs at a time.
"""

from __future__ import annotations

import select
import threading
import time
from collections.abc import Callable, Collection, Generator, Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from .transfer import Message, Operation, Outcome

#: Longest a step waits for input (loop seconds): the granularity of every timer.
STEP_S = 0.01


class Link(Protocol):
    """What the loop asks of a link (:class:`~.connection.Link` is the one; the loop needs only
    this, so the two modules do not import each other)."""

    closed: bool
    loop: Loop

    @property
    def vehicle_id(self) -> int | None: ...

    def fileno(self) -> int | None: ...

    def read(self, now: float) -> list[Message]: ...

    def poll(self, now: float) -> None: ...

    def begin(self, op: Operation, now: float) -> None: ...

    def end(self, op: Operation, timed_out_s: float | None = None) -> Outcome: ...

    def move_to(self, loop: Loop) -> None: ...


class World(Protocol):
    """Where time comes from and how the loop waits for input.

    ``wait`` may return the links that have input (the others are not read this step);
    ``None`` means: read them all."""

    def now(self) -> float: ...

    def wait(self, links: Sequence[Link], timeout_s: float) -> Collection[Link] | None: ...


class RealTime:
    """The real clock (``time.monotonic``) and real sockets (``select``)."""

    def now(self) -> float:
        return time.monotonic()

    def wait(self, links: Sequence[Link], timeout_s: float) -> Collection[Link] | None:
        """Block until a socket is readable (or ``timeout_s``); the links to read: those with
        input, and those without a socket (an in-memory connection), which are always read."""
        by_fd: dict[int, Link] = {}
        always: list[Link] = []
        for lk in links:
            fd = lk.fileno()
            if fd is None or fd < 0:
                always.append(lk)
            else:
                by_fd[fd] = lk
        if not by_fd:
            time.sleep(timeout_s)
            return None
        try:
            ready, _, _ = select.select(list(by_fd), [], [], timeout_s)
        except (OSError, ValueError):  # a link closed under us: its read says so
            return None
        return [by_fd[fd] for fd in ready] + always


class Machine(Protocol):
    """A ground-station machine driven by the loop (the flight)."""

    def on_message(self, vehicle_id: int, msg: Message, now: float) -> list[tuple[int, Message]]: ...

    def poll(self, now: float) -> list[tuple[int, Message]]: ...


@dataclass(frozen=True)
class Run:
    """A task step: run ``op`` on ``link``; the task is resumed with its :class:`Outcome`."""

    link: Link
    op: Operation
    timeout_s: float | None = None
    on_progress: Callable[[int, int], None] | None = None


@dataclass(frozen=True)
class WaitFor:
    """A task step: wait until ``condition()`` (checked every step); resumed with a bool."""

    condition: Callable[[], bool]
    timeout_s: float


Step = Run | WaitFor
Task = Generator[Step, Any, Any]

#: Seconds between progress callbacks of a running operation.
PROGRESS_PERIOD_S = 0.05


class _TaskState:
    """One task in the loop: the generator and the step it waits on."""

    def __init__(self, gen: Task) -> None:
        self.gen = gen
        self.step: Step | None = None
        self.deadline: float | None = None
        self.next_progress = 0.0
        self.done = False
        self.value: Any = None
        self.error: BaseException | None = None

    def resume(self, value: Any, now: float) -> None:
        """Send ``value`` into the task and start the step it yields next."""
        error: BaseException | None = None
        while True:
            try:
                step = self.gen.throw(error) if error is not None else self.gen.send(value)
            except StopIteration as stop:
                self.done, self.value, self.step = True, stop.value, None
                return
            except Exception as err:  # noqa: BLE001 - handed to the caller of run_tasks
                self.done, self.error, self.step = True, err, None
                return
            error = None
            self.step = step
            self.deadline = None if step.timeout_s is None else now + step.timeout_s
            if isinstance(step, Run):
                try:
                    step.link.begin(step.op, now)
                except Exception as err:  # noqa: BLE001 - raised inside the task, at its yield
                    error = err
                    continue
            return

    def check(self, now: float) -> None:
        step = self.step
        if step is None:
            return
        if isinstance(step, WaitFor):
            met = step.condition()
            if met or (self.deadline is not None and now >= self.deadline):
                self.resume(met, now)
            return
        if step.on_progress is not None and now >= self.next_progress:
            self.next_progress = now + PROGRESS_PERIOD_S
            step.on_progress(*step.op.progress)
        late = self.deadline is not None and now >= self.deadline
        if step.op.done or step.link.closed or late:
            outcome = step.link.end(step.op, step.timeout_s if late else None)
            if step.on_progress is not None:
                step.on_progress(*step.op.progress)
            self.resume(outcome, now)


class Loop:
    """The I/O loop of a set of links (see the module docstring)."""

    def __init__(self, world: World | None = None) -> None:
        self.world: World = world or RealTime()
        self.links: list[Link] = []
        self.machines: list[Machine] = []
        self._driving = threading.RLock()

    def now(self) -> float:
        return self.world.now()

    def add(self, link: Link) -> None:
        if link not in self.links:
            self.links.append(link)

    def remove(self, link: Link) -> None:
        if link in self.links:
            self.links.remove(link)

    def link_for(self, vehicle_id: int) -> Link | None:
        return next((lk for lk in self.links if lk.vehicle_id == vehicle_id), None)

    # ---------------------------------------------------------------- one step

    def step(self, max_wait_s: float = STEP_S) -> float:
        """Wait (at most ``max_wait_s``) for input, read and dispatch it, poll every machine
        and link, send what they answer. Returns the loop time of the step."""
        with self._driving:
            world = self.world
            live = [lk for lk in self.links if not lk.closed]
            ready = world.wait(live, max_wait_s)
            for link in live if ready is None else ready:
                now = world.now()  # per link: reading a busy one takes time
                msgs = link.read(now)
                if msgs and self.machines:
                    vid = link.vehicle_id
                    for msg in msgs:
                        for machine in list(self.machines):
                            self.send(machine.on_message(vid, msg, now))
            now = world.now()
            for link in live:
                link.poll(now)
            for machine in list(self.machines):
                self.send(machine.poll(now))
            return now

    def send(self, out: Iterable[tuple[int, Message]]) -> None:
        """Send each ``(vehicle id, message)`` on that vehicle's link."""
        for vid, msg in out:
            link = self.link_for(vid)
            if link is not None:
                link.send(msg)

    # ---------------------------------------------------------------- driving

    def run_until(self, condition: Callable[[], bool], timeout_s: float | None = None,
                  on_step: Callable[[float], None] | None = None) -> bool:
        """Step until ``condition()`` holds (True) or ``timeout_s`` loop seconds pass (False)."""
        deadline = None if timeout_s is None else self.now() + timeout_s
        while not condition():
            now = self.step()
            if on_step is not None:
                on_step(now)
            if deadline is not None and now >= deadline:
                return condition()
        return True

    def run_tasks(self, tasks: Sequence[Task]) -> list[Any]:
        """Run every task to its end, all at once; their return values in order. The first
        task that raised has its exception re-raised once all have ended."""
        states = [_TaskState(t) for t in tasks]
        now = self.now()
        for st in states:
            st.resume(None, now)

        def all_done() -> bool:
            return all(st.done for st in states)

        def check(now: float) -> None:
            for st in states:
                if not st.done:
                    st.check(now)

        self.run_until(all_done, on_step=check)
        for st in states:
            if st.error is not None:
                raise st.error
        return [st.value for st in states]

    def run_task(self, task: Task) -> Any:
        """Run one task to its end and return its value (or raise its exception)."""
        return self.run_tasks([task])[0]

    def drive(self, machine: Machine, done: Callable[[], bool], timeout_s: float | None = None,
              on_step: Callable[[float], None] | None = None) -> bool:
        """Feed ``machine`` every message and poll it each step until ``done()``."""
        self.machines.append(machine)
        try:
            return self.run_until(done, timeout_s, on_step)
        finally:
            self.machines.remove(machine)


def shared_loop(links: Sequence[Link]) -> Loop:
    """The one loop that drives all of ``links`` (moving them onto the first one's loop when
    they were opened apart)."""
    if not links:
        return Loop()
    loop = links[0].loop
    for link in links[1:]:
        if link.loop is not loop:
            link.move_to(loop)
    return loop


def outcome_task(link: Link, op: Operation, timeout_s: float | None = None,
                 on_progress: Callable[[int, int], None] | None = None) -> Task:
    """A task that runs one operation and returns its outcome."""
    out: Outcome = yield Run(link, op, timeout_s, on_progress)
    return out
