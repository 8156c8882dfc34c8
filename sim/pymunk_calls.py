"""The four pymunk calls of one physics step of a :class:`sim.world.World`.

Per physics step a world writes its control bodies' velocities, steps the
space, reads every body's state and reads the contacts (arbiters). For the
4-10 bodies of a task world the C step takes a few microseconds, and
pymunk's public wrappers add about as much again per call:
``pymunk.batch`` builds its C argument struct on every call, ``Space.step``
runs bookkeeping for collision callbacks and for bodies added or removed
during a step. :class:`FastCalls` builds the structs once and calls the
same C functions directly, which takes about 40 % off a world's step
(``benchmarks/bench_sim.py`` prints both). That needs pymunk's private
cffi module, so a pymunk without these internals gets :class:`PublicCalls`
(same results, ``tests/test_sim_world.py`` compares them). Skipping
``Space.step``'s bookkeeping is safe because a finalized World registers no
collision callbacks and refuses to add or remove anything.

Layouts (``pymunk.batch.get_body_layout`` / ``get_arbiter_layout``): body
rows in the space's body order, world frame: :data:`STATE` ``[angle, x, y,
vx, vy, omega]`` (rad, m, m/s, rad/s), :data:`VELOCITY` ``[vx, vy,
omega]``; arbiter rows (ints) :data:`ARBITER` ``[body a id, body b id,
contact count]``.
"""

from __future__ import annotations

import functools

import pymunk.batch as pb

_F, _A = pb.BodyFields, pb.ArbiterFields
STATE = _F.POSITION | _F.ANGLE | _F.VELOCITY | _F.ANGULAR_VELOCITY
VELOCITY = _F.VELOCITY | _F.ANGULAR_VELOCITY
ARBITER = _A.BODY_A_ID | _A.BODY_B_ID | _A.CONTACT_COUNT

try:                                    # the C functions behind pymunk.batch and Space.step
    from pymunk._chipmunk import ffi as _ffi
    from pymunk._chipmunk import lib as _lib
    _ITERATORS = {k: _ffi.addressof(_lib, f"pmSpace{k}IteratorFuncBatched") for k in ("BodyGet", "BodySet", "Arbiter")}
    _C = (_lib.cpSpaceStep, _lib.cpSpaceEachBody, _lib.cpSpaceEachCachedArbiter)
    _FLOAT_BYTES = _ffi.sizeof("cpFloat")
    FAST = True                         # read when a World is finalized; tests set it False
except Exception:                       # noqa: BLE001 -- any change of pymunk's internals
    FAST = False


class PublicCalls:
    """The calls through pymunk's public API, for one space stepped by ``dt`` s.

    ``set_velocities()`` gives every body the ``VELOCITY`` row of ``setbuf``
    (a ``pymunk.batch.Buffer`` bound to the records); ``step()`` advances
    ``dt``; ``get_state()`` returns the bytes of the ``(n_bodies, 6)``
    float64 ``STATE`` rows (valid until the next call); ``get_arbiters()``
    appends the ``ARBITER`` rows of every cached arbiter to ``arbbuf``;
    ``has_arbiters()`` says whether ``arbbuf`` holds any.
    """

    def __init__(self, space, dt, setbuf, getbuf, arbbuf):
        self.space, self.dt = space, dt
        self.setbuf, self.getbuf, self.arbbuf = setbuf, getbuf, arbbuf

    def set_velocities(self):
        pb.set_space_bodies(self.space, VELOCITY, self.setbuf)

    def step(self):
        self.space.step(self.dt)

    def get_state(self):
        self.getbuf.clear()
        pb.get_space_bodies(self.space, STATE, self.getbuf)
        return self.getbuf.float_buf()

    def get_arbiters(self):
        pb.get_space_arbiters(self.space, ARBITER, self.arbbuf)

    def has_arbiters(self):
        return len(self.arbbuf.int_buf()) > 0


class FastCalls(PublicCalls):
    """:class:`PublicCalls` with the C argument structs built once (module docstring)."""

    def __init__(self, space, dt, setbuf, getbuf, arbbuf):
        super().__init__(space, dt, setbuf, getbuf, arbbuf)
        c_step, each_body, each_arbiter = _C
        sp = space._space

        def bound(each, iterator, buf, fields):       # what pymunk.batch builds on every call
            args = _ffi.new("pmBatchedData *")
            args.fields, args.floatArray, args.intArray = fields.value, buf._float_arr, buf._int_arr
            return functools.partial(each, sp, _ITERATORS[iterator], args)
        self._set = bound(each_body, "BodySet", setbuf, VELOCITY)
        self._get = bound(each_body, "BodyGet", getbuf, STATE)
        self.get_arbiters = bound(each_arbiter, "Arbiter", arbbuf, ARBITER)
        self.step = functools.partial(c_step, sp, dt)
        self._set_floats, self._get_floats = setbuf._float_arr, getbuf._float_arr   # C (num, max, arr)
        self._arbiter_ints = arbbuf._int_arr

    def set_velocities(self):
        self._set_floats.num = 0            # the C loop reads the records from index 0
        self._set()

    def has_arbiters(self):
        return self._arbiter_ints.num > 0

    def get_state(self):
        floats = self._get_floats
        floats.num = 0                      # Buffer.clear(); the C loop appends
        self._get()
        return _ffi.buffer(floats.arr, _FLOAT_BYTES * floats.num)   # Buffer.float_buf()


def space_calls(space, dt, setbuf, getbuf, arbbuf):
    """:class:`FastCalls` if pymunk's internals are there (and :data:`FAST`), else :class:`PublicCalls`."""
    return (FastCalls if FAST else PublicCalls)(space, dt, setbuf, getbuf, arbbuf)
