"""An opt-in timing hook for the systems' Python callbacks.

``@timed`` wraps a LeafSystem callback of the form ``f(self, context, x)``
(an output or cache-entry calc, ``x`` the output value; or a discrete-update
callback, ``x`` the ``DiscreteValues``, declared with
``@timed(kind="update")``). While no ``CallTimer`` is active, the wrapper only
checks a module-level slot and calls through: same arguments, same return
value, same exceptions.

Inside ``with CallTimer() as timer:`` every call of a wrapped callback, from
any system and any context, is appended to ``timer.calls`` as a
``CallRecord``:

- ``system``: ``self.get_name()`` (the name the diagram gives the system; the
  class name if it has none), ``time``: ``context.get_time()``, i.e. the tick
  of a periodic controller; ``callback``: the function's qualified name;
  ``kind``: ``"calc"`` or ``"update"``;
- ``inclusive_ns``: wall time of the call (``time.perf_counter_ns``),
  everything it triggers through ``Eval`` included;
- ``exclusive_ns``: ``inclusive_ns`` minus the inclusive time of the timed
  calls nested in it, *and* minus their bookkeeping (the timer's own work in
  a nested call is charged to no one). What is left is the callback's own
  Python and numpy work, Drake's dispatch of its ``Eval`` calls (cache
  checks, the pybind11 crossing), and any *untimed* callback it triggers:
  e.g. the tiny lambdas of the vector diagnostic ports, or the
  ``actuation``/``tasks`` output lambdas that only read a cache entry, are
  charged to the timed callback that evaluates them;
- ``outermost``: the call is not nested in another timed call of the same
  system (so summing ``inclusive_ns`` over outermost calls does not count a
  system twice); ``depth``: how many timed calls enclose it.

``CallTimer(cpu=True)`` also records the thread's CPU time
(``time.thread_time_ns``) of each call, inclusive and exclusive in the same
way (``inclusive_cpu_ns``, ``exclusive_cpu_ns``; 0 otherwise): time the
thread spent descheduled is then visible as the difference.

``CallTimer(kinds=("update",))`` times only the discrete-update callbacks;
the calc callbacks then run exactly as with no timer (the slot of their kind
stays empty), which is how a caller can time the update phase without
perturbing the time it measures around an output ``Eval``.

Overhead (measured with ``measure_overhead`` on this project's shared 2-vCPU
VM, Python 3.11, several runs under varying load): inactive, the wrapper
adds 0.045-0.07 us per call (quiet) to ~0.15 us (load 8); the paper
controller makes ~12 wrapped calls per tick: 0.5-2 us per tick, against
500-1500 us for the tick; active, a
timed call costs 1.3-2.4 us of bookkeeping (quiet) to ~6 us (load 8),
and ~1 us more with ``cpu=True``. The nested-call part of it is
removed from the parents' exclusive times; the ~0.1 us of the wrapper's
entry (before its first clock read) is not, and the total shows in any time
measured around the timed calls. Only one ``CallTimer`` can be active
at a time; it is not thread-safe (Drake's Simulator calls back from one
thread).
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Iterable
from typing import NamedTuple

KINDS = ("calc", "update")

# One slot per kind: the active timer, or None. The wrappers close over their
# kind's slot, so the inactive path is one list index and one comparison.
_SLOTS: dict[str, list] = {kind: [None] for kind in KINDS}

_clock = time.perf_counter_ns
_cpu_clock = time.thread_time_ns


class CallRecord(NamedTuple):
    """One timed call (see the module docstring); the ``*_cpu_ns`` fields are
    0 unless the timer was made with ``cpu=True``."""

    system: str
    time: float
    callback: str
    kind: str
    inclusive_ns: int
    exclusive_ns: int
    outermost: bool
    depth: int
    inclusive_cpu_ns: int = 0
    exclusive_cpu_ns: int = 0


class TickTotals(NamedTuple):
    """The calls of one system at one context time, summed (inclusive times
    over its outermost calls only)."""

    exclusive_ns: int
    inclusive_ns: int
    calls: int
    exclusive_cpu_ns: int = 0
    inclusive_cpu_ns: int = 0


def timed(fn: Callable | None = None, *, kind: str = "calc"):
    """Decorates a callback ``f(self, context, x)`` of a LeafSystem.

    Use ``@timed`` on calc methods (output ports, cache entries) and
    ``@timed(kind="update")`` on discrete-update callbacks.
    """
    if fn is None:
        return functools.partial(timed, kind=kind)
    if kind not in _SLOTS:
        raise ValueError(f"timed: kind must be one of {KINDS}, got {kind!r}")
    slot = _SLOTS[kind]
    label = fn.__qualname__

    @functools.wraps(fn)
    def wrapper(self, context, x):
        timer = slot[0]
        if timer is None:
            return fn(self, context, x)
        return timer._run(fn, label, kind, self, context, x)

    wrapper.timed_kind = kind
    return wrapper


class CallTimer:
    """Activates ``timed`` and collects one ``CallRecord`` per call.

    Args:
        kinds: which callbacks to time, ``"calc"`` and/or ``"update"``.
        cpu: also measure the calling thread's CPU time
            (``time.thread_time_ns``), inclusive and exclusive like the wall
            time: unlike wall time, it leaves out the time the thread was
            descheduled, which on a loaded machine dominates the tails. Costs
            two more clock reads per call (~0.3-0.8 us each on this VM; kept
            out of the exclusive times like the rest of the bookkeeping).
    """

    def __init__(self, kinds: Iterable[str] = KINDS, *, cpu: bool = False):
        self.kinds = tuple(kinds)
        for k in self.kinds:
            if k not in _SLOTS:
                raise ValueError(f"CallTimer: unknown kind {k!r}; kinds are {KINDS}")
        self.cpu = bool(cpu)
        self.calls: list[CallRecord] = []
        self._stack: list[int] = []  # nested time of the open calls' children
        self._cpu_stack: list[int] = []  # the same in CPU time
        self._open: dict[str, int] = {}  # open calls per system name
        self._names: dict[object, str] = {}

    def __enter__(self) -> CallTimer:
        if any(slot[0] is not None for slot in _SLOTS.values()):
            raise RuntimeError("CallTimer: another CallTimer is already active")
        for k in self.kinds:
            _SLOTS[k][0] = self
        return self

    def __exit__(self, *exc) -> None:
        for k in self.kinds:
            _SLOTS[k][0] = None

    def _name(self, system) -> str:
        name = self._names.get(system)
        if name is None:
            name = system.get_name() or type(system).__name__
            self._names[system] = name
        return name

    def _run(self, fn, label, kind, system, context, x):
        if self.cpu:
            return self._run_cpu(fn, label, kind, system, context, x)
        t0 = _clock()
        name = self._name(system)
        t = context.get_time()
        opened = self._open.get(name, 0)
        self._open[name] = opened + 1
        stack = self._stack
        stack.append(0)
        t1 = _clock()
        try:
            return fn(system, context, x)
        finally:
            t2 = _clock()
            nested = stack.pop()
            self._open[name] = opened
            inclusive = t2 - t1
            self.calls.append(
                CallRecord(
                    name,
                    t,
                    label,
                    kind,
                    inclusive,
                    inclusive - nested,
                    opened == 0,
                    len(stack),
                )
            )
            if stack:
                # The parent excludes this call and its bookkeeping.
                stack[-1] += _clock() - t0

    def _run_cpu(self, fn, label, kind, system, context, x):
        t0 = _clock()
        c0 = _cpu_clock()
        name = self._name(system)
        t = context.get_time()
        opened = self._open.get(name, 0)
        self._open[name] = opened + 1
        stack, cpu_stack = self._stack, self._cpu_stack
        stack.append(0)
        cpu_stack.append(0)
        c1 = _cpu_clock()
        t1 = _clock()
        try:
            return fn(system, context, x)
        finally:
            t2 = _clock()
            c2 = _cpu_clock()
            nested, nested_cpu = stack.pop(), cpu_stack.pop()
            self._open[name] = opened
            inclusive, inclusive_cpu = t2 - t1, c2 - c1
            self.calls.append(
                CallRecord(
                    name,
                    t,
                    label,
                    kind,
                    inclusive,
                    inclusive - nested,
                    opened == 0,
                    len(stack),
                    inclusive_cpu,
                    inclusive_cpu - nested_cpu,
                )
            )
            if stack:
                cpu_stack[-1] += _cpu_clock() - c0
                stack[-1] += _clock() - t0

    def per_tick(self) -> dict[tuple[str, float], TickTotals]:
        """``{(system, context time): TickTotals}`` over all calls."""
        sums: dict[tuple[str, float], list[int]] = {}
        for c in self.calls:
            s = sums.setdefault((c.system, c.time), [0, 0, 0, 0, 0])
            s[0] += c.exclusive_ns
            s[2] += 1
            s[3] += c.exclusive_cpu_ns
            if c.outermost:
                s[1] += c.inclusive_ns
                s[4] += c.inclusive_cpu_ns
        return {key: TickTotals(*s) for key, s in sums.items()}

    def systems(self) -> list[str]:
        """The names of the systems that made timed calls (in the order their
        first calls returned: a nested call is recorded before its caller)."""
        return list(dict.fromkeys(c.system for c in self.calls))


def measure_overhead(calls: int = 100_000) -> dict[str, float]:
    """Per-call cost [us] of the wrapper on a trivial callback: ``inactive``
    (no timer), ``active`` (a ``CallTimer`` recording) and ``active_cpu``
    (one with ``cpu=True``), each minus the undecorated call. Medians of 5
    repeats."""

    class _Context:
        def get_time(self):
            return 0.0

    class _System:
        def get_name(self):
            return "probe"

        def plain(self, context, x):
            return x

        wrapped = timed(plain)

    system, context = _System(), _Context()

    def loop(fn) -> float:
        t0 = _clock()
        for _ in range(calls):
            fn(context, 1)
        return (_clock() - t0) / calls * 1e-3

    def median(fn) -> float:
        return sorted(loop(fn) for _ in range(5))[2]

    def active_loop(cpu: bool) -> float:
        with CallTimer(cpu=cpu):
            return loop(system.wrapped)

    base = median(system.plain)
    inactive = median(system.wrapped)
    active = sorted(active_loop(False) for _ in range(5))[2]
    active_cpu = sorted(active_loop(True) for _ in range(5))[2]
    return {
        "inactive": inactive - base,
        "active": active - base,
        "active_cpu": active_cpu - base,
    }
