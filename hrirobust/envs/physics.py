"""N simulations of one MuJoCo model stepped together on MuJoCo's batch API.

`BatchStepper` keeps each env's state as a row of a `mujoco.batch.Batch` (MuJoCo >= 4): one C
call steps every env, on a C thread pool, bit-identical to a loop of `mj_step` over one `MjData`
per env at any thread count. (Sensors, if the model has any, are computed on the last sub-step
only, the one whose values a step leaves, in a second call.) Tasks read the batch as (N, ...)
arrays (`view("site_xpos")`), with no Python per env, and contact forces through
`ContactSensors`: MuJoCo contact sensors between named bodies, whose values are
`mj_contactForce`'s. Where code needs a whole `MjData` (resets, Jacobians, rendering, the contact
list), `datas[i]` is env i's, copied from the batch when it is indexed; what is written to it
reaches the batch before the batch's next call.

The thread count comes from the `threads` argument, else the `HRIROBUST_PHYSICS_THREADS`
environment variable, else 1: training processes are often fanned out one per core (population
members, recipe `--jobs`), where more threads would only oversubscribe the machine.
"""

from __future__ import annotations

import operator
import os
from collections.abc import Mapping
from typing import NamedTuple

import mujoco
import numpy as np
from mujoco.batch import Batch

from hrirobust.core.errors import UsageError

ENV_VAR = "HRIROBUST_PHYSICS_THREADS"
_STATE = mujoco.mjtState.mjSTATE_INTEGRATION
_NO_SENSORS = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)


def cpu_cores() -> int:
    """The CPU cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def never_collides(model: mujoco.MjModel) -> bool:
    """Whether no two geoms of `model` can ever touch: no explicit contact pairs, no flexes, and
    no geom whose contype shares a bit with another's conaffinity. Collision detection then finds
    nothing at every step, so disabling it (`skip_collisions`) leaves every step bit-identical."""
    if model.npair or model.nflex:
        return False
    ct, ca = model.geom_contype.astype(np.int64), model.geom_conaffinity.astype(np.int64)
    match = (ct[:, None] & ca[None, :]) != 0
    np.fill_diagonal(match, False)  # a geom is never paired with itself
    return not match.any()


def skip_collisions(model: mujoco.MjModel) -> bool:
    """Disable collision detection (`mjDSBL_CONTACT`) in `model`, in place, where it can never
    find a contact (`never_collides`): the same simulation, bit for bit, without the broad phase
    each step runs regardless (~17% of a Reacher step). Returns whether it did."""
    if not never_collides(model):
        return False
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    return True


def physics_threads(threads: int | None, num_envs: int) -> int:
    """The thread count to use for `num_envs` envs (argument, else $HRIROBUST_PHYSICS_THREADS, else 1)."""
    if threads is None:
        raw = os.environ.get(ENV_VAR, "1")
        try:
            threads = int(raw)
        except ValueError:
            raise UsageError(f"{ENV_VAR}={raw!r}: give a whole number of threads (1 = no threads)") from None
    if threads < 1:
        raise UsageError(f"physics threads must be at least 1, got {threads} (1 = no threads)")
    return max(1, min(int(threads), int(num_envs)))


class BatchStepper:
    """`num_envs` simulations of `model`, stepped together (`step`) and read as (N, ...) arrays
    (`view`, `qpos`, `qvel`).

    The batch copies `model` when it is first used (the first `view`, `step` or `datas[i]`), so
    edits to the model made before then count and later ones do not.

    `datas[i]` is an `MjData` copy of env i, made when indexed, with the derived fields of its
    last step (as `mj_step` leaves them). It stays valid until the next `step`: index again
    afterwards. Changes made to it (state, controls) are written back before the next `step`, when
    `qpos`/`qvel` are read, or by `sync()`, which also recomputes the env's derived fields in the
    batch; they override writes made to the same env through the state views in between, and a
    copy does not see such writes made after it was taken.
    """

    def __init__(self, model: mujoco.MjModel, num_envs: int, threads: int | None = None):
        self.model = model
        self.num_envs = int(num_envs)
        self.threads = physics_threads(threads, self.num_envs)
        self._batch: Batch | None = None
        self._views: dict[str, np.ndarray] = {}
        self._mirrors: dict[int, mujoco.MjData] = {}
        self._seen: dict[int, np.ndarray] = {}  # env -> state its mirror had when last in step with the batch
        self._buf = np.zeros(mujoco.mj_stateSize(model, _STATE))
        self.datas = _Rows(self)
        # sensors without delays or intervals are a function of the state: computing them on
        # the last sub-step only gives the same values (a step leaves the last sub-step's)
        self._sensors_once = (model.nsensor > 0 and not np.any(model.sensor_delay) and not np.any(model.sensor_interval)
                              and not model.opt.disableflags & _NO_SENSORS)

    @property
    def batch(self) -> Batch:
        if self._batch is None:
            # persistent: one MjData per env, so a copy of an env carries its contacts and
            # constraint forces from its last step, and copying costs no mj_forward
            self._batch = Batch(self.model, self.num_envs, nthread=self.threads, persistent=True)
            if self._sensors_once:
                self._flags = self._batch.expand("opt.disableflags")
                self._flags_on = self._flags.copy()
                self._flags_off = self._flags_on | _NO_SENSORS
        return self._batch

    def view(self, name: str) -> np.ndarray:
        """The live (N, ...) array of an `MjData` field (`mujoco.batch.DATA_FIELDS`): state fields
        (qpos, qvel, ctrl, ...) are writable views of the state rows, derived fields are read-only
        and describe the state before the last sub-step, as after `mj_step`."""
        v = self._views.get(name)
        if v is None:
            v = self._views[name] = self.batch.bind(name)
        return v

    def state(self, name: str) -> np.ndarray:
        """`view(name)` of a state field, after writing back changed `datas[i]`."""
        self.flush()
        return self.view(name)

    @property
    def qpos(self) -> np.ndarray:
        """(N, nq) joint positions, writable."""
        return self.state("qpos")

    @property
    def qvel(self) -> np.ndarray:
        """(N, nv) joint velocities, writable."""
        return self.state("qvel")

    def data(self, i: int) -> mujoco.MjData:
        """Env i's `MjData` (see the class docstring)."""
        i = operator.index(i)
        if not -self.num_envs <= i < self.num_envs:
            raise IndexError(f"env {i} of {self.num_envs}")
        i %= self.num_envs
        d = self._mirrors.get(i)
        if d is None:
            d = self._mirrors[i] = mujoco.MjData(self.model)
        if i not in self._seen:
            self.batch.get_data(i, d)
            seen = np.zeros_like(self._buf)
            mujoco.mj_getState(self.model, d, seen, _STATE)
            self._seen[i] = seen
        return d

    def _write_back(self) -> list[int]:
        """Copy the state of every env copy changed since it was taken into the batch; the envs."""
        changed = []
        for i, seen in self._seen.items():
            mujoco.mj_getState(self.model, self._mirrors[i], self._buf, _STATE)
            if not np.array_equal(self._buf, seen):
                seen[:] = self._buf
                self.batch.state[i] = self._buf
                changed.append(i)
        return changed

    def flush(self) -> None:
        """Write the state of changed `datas[i]` back into the batch."""
        if self._seen:
            self._write_back()

    def sync(self) -> None:
        """Write changed `datas[i]` back and recompute those envs' derived fields (`mj_forward`)."""
        if self._seen:
            rows = self._write_back()
            if rows:
                self.batch.forward(sorted(rows))  # the batch API takes sorted, unique ids

    def step(self, ctrl: np.ndarray, nstep: int) -> None:
        """Set every env's controls to its row of `ctrl` (N, nu) and run `nstep` MuJoCo steps."""
        if self._seen:
            self._write_back()
            self._seen.clear()
        self.view("ctrl")[:] = ctrl
        nstep = int(nstep)
        if self._sensors_once and nstep > 1:
            self._flags[:] = self._flags_off
            self.batch.step(nstep=nstep - 1)
            self._flags[:] = self._flags_on
            nstep = 1
        self.batch.step(nstep=nstep)

    def close(self) -> None:
        self._batch = None
        self._views.clear()
        self._mirrors.clear()
        self._seen.clear()


class _Rows:
    """`BatchStepper.datas`: a sequence of the envs' `MjData` copies."""

    def __init__(self, stepper: BatchStepper):
        self._stepper = stepper

    def __len__(self) -> int:
        return self._stepper.num_envs

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self._stepper.data(j) for j in range(*i.indices(len(self)))]
        return self._stepper.data(i)

    def __iter__(self):
        return (self._stepper.data(i) for i in range(len(self)))


def contact_forces(model: mujoco.MjModel, d: mujoco.MjData, group_a: np.ndarray, group_b: np.ndarray):
    """Normal forces (k,), positions (k, 3) and geom pairs (k, 2) of d's contacts between two
    geom groups (boolean masks over geoms), in contact order."""
    n = d.ncon
    if n == 0:
        return np.zeros(0), np.zeros((0, 3)), np.zeros((0, 2), dtype=np.int64)
    g = d.contact.geom[:n]
    idx = np.flatnonzero((group_a[g[:, 0]] & group_b[g[:, 1]]) | (group_b[g[:, 0]] & group_a[g[:, 1]]))
    f = np.zeros(len(idx))
    f6 = np.zeros(6)
    for j, c in enumerate(idx):
        mujoco.mj_contactForce(model, d, int(c), f6)
        f[j] = f6[0]
    return f, d.contact.pos[idx].copy(), g[idx].copy()


class Contacts(NamedTuple):
    """One pair's contacts in every env, padded to W slots: each sensor's in MuJoCo's contact
    order, one sensor after the other."""

    count: np.ndarray
    """(N,) int: number of contacts."""
    force: np.ndarray
    """(N, W) normal force of each contact (N), 0 in empty slots."""
    pos: np.ndarray
    """(N, W, 3) world position of each contact, 0 in empty slots."""
    valid: np.ndarray
    """(N, W) bool: the slot holds a contact."""
    total: np.ndarray
    """(N,) sum of the normal forces."""


class ContactReading(Mapping):
    """`ContactSensors.read`'s result: a mapping {pair name: Contacts}, each made (and kept) when
    first asked for, so a task pays only for what it reads; `totals` are every pair's summed
    forces at once and `valid(name)` one pair's filled slots."""

    def __init__(self, lay: dict, force: np.ndarray, pos: np.ndarray, slot: np.ndarray,
                 valid: np.ndarray | None, found: np.ndarray):
        self._lay, self._force, self._pos, self._slot, self._found = lay, force, pos, slot, found
        self._valid = valid  # (N, P, W) once known (always after an overflow)
        self._made: dict[str, Contacts] = {}
        self._count: np.ndarray | None = None
        self.totals = np.add.reduce(force, 2)
        """(N, P) sum of the normal forces of each pair (`ContactSensors.index`)."""

    def valid(self, name: str) -> np.ndarray:
        """(N, W) bool: pair `name`'s slots that hold a contact."""
        i = self._lay["index"][name]
        return self._slot[:, i] > 0 if self._valid is None else self._valid[:, i]

    def __getitem__(self, name: str) -> Contacts:
        got = self._made.get(name)
        if got is None:
            i = self._lay["index"][name]  # KeyError for an unknown pair, as a dict
            if self._count is None:
                self._count = (self._found @ self._lay["per_pair"]).astype(np.int64)
            got = self._made[name] = Contacts(self._count[:, i], self._force[:, i], self._pos[:, i],
                                              self.valid(name), self.totals[:, i])
        return got

    def __iter__(self):
        return iter(self._lay["index"])

    def __len__(self) -> int:
        return len(self._lay["index"])


_SENSOR_DATA = 1 | 2 | 16  # found, force, pos: 7 numbers per slot
_SLOT = 7
_OBJ = {"body": mujoco.mjtObj.mjOBJ_BODY, "subtree": mujoco.mjtObj.mjOBJ_XBODY, "geom": mujoco.mjtObj.mjOBJ_GEOM}


def _side(name: str, side: str) -> tuple[str, str]:
    kind, _, obj = side.partition(":")
    if kind not in _OBJ or not obj:
        raise ValueError(f"contact pair {name!r}: side {side!r} is not body:NAME, subtree:NAME or geom:NAME")
    return kind, obj


class ContactSensors:
    """Contact forces between named pairs, read for every env at once from MuJoCo contact sensors.

    `pairs` maps a name to (first, second) or (first, second, slots). A side is "body:NAME",
    "subtree:NAME" (the body and its descendants) or "geom:NAME", and a second side None matches
    anything. Either may be a tuple of sides: one sensor for each (first, second) combination,
    their slots side by side (`("body:food0", "body:food1"), "subtree:torso", 1` gives slot k to
    food k). `add_to(spec)` adds the sensors (before compiling); `read(stepper)` returns
    {name: Contacts} after a step. A sensor holds up to `slots` contacts (default 8); an env with
    more is read from its `MjData`, so the result is exact either way. The sensors change nothing
    in the simulation; their forces are `mj_contactForce`'s.
    """

    def __init__(self, pairs: dict[str, tuple], slots: int = 8):
        self.pairs: dict[str, list[tuple[str, str | None, int]]] = {}
        for name, (a, b, *k) in pairs.items():
            firsts = a if isinstance(a, (tuple, list)) else (a,)
            seconds = b if isinstance(b, (tuple, list)) else (b,)
            for side in (*firsts, *seconds):
                if side is not None:
                    _side(name, side)
            if not firsts or not seconds or None in firsts:
                raise ValueError(f"contact pair {name!r}: give a first side and a second side or None")
            self.pairs[name] = [(x, y, int(k[0]) if k else int(slots)) for x in firsts for y in seconds]
        self._layout: dict | None = None

    def add_to(self, spec: mujoco.MjSpec) -> None:
        for name, sensors in self.pairs.items():
            for j, (a, b, k) in enumerate(sensors):
                ka, na = _side(name, a)
                s = spec.add_sensor(name=f"contact/{name}/{j}", type=mujoco.mjtSensor.mjSENS_CONTACT,
                                    objtype=_OBJ[ka], objname=na)
                if b is not None:
                    kb, nb = _side(name, b)
                    s.reftype, s.refname = _OBJ[kb], nb
                s.intprm[:3] = [_SENSOR_DATA, 0, k]  # data, reduce "none" (contact order), num

    @staticmethod
    def _mask(m: mujoco.MjModel, side: str | None) -> np.ndarray:
        """The geoms a side matches."""
        if side is None:
            return np.ones(m.ngeom, dtype=bool)
        kind, name = _side("", side)
        if kind == "geom":
            return np.arange(m.ngeom) == m.geom(name).id
        root = m.body(name).id
        if kind == "body":
            return m.geom_bodyid == root
        inside = np.zeros(m.nbody, dtype=bool)
        for b in range(m.nbody):  # parents come before children
            inside[b] = b == root or (b > 0 and inside[m.body_parentid[b]])
        return inside[m.geom_bodyid]

    def _build(self, m: mujoco.MjModel, n: int) -> dict:
        """Gather indices into [sensordata, 0] that lay every pair's slots side by side."""
        sensors, slots = [], []  # per sensor: (pair, adr, k, masks); per pair: [(sensor, rank)]
        for p, (name, spec) in enumerate(self.pairs.items()):
            mine = []
            for j, (a, b, k) in enumerate(spec):
                sid = len(sensors)
                sensors.append((p, int(m.sensor(f"contact/{name}/{j}").adr[0]), k, self._mask(m, a), self._mask(m, b)))
                mine += [(sid, r) for r in range(k)]
            slots.append(mine)
        zero, width = m.nsensordata, max(len(x) for x in slots)
        base = np.full((len(slots), width), zero)  # (P, W) address of each slot
        for p, mine in enumerate(slots):
            for w, (sid, r) in enumerate(mine):
                base[p, w] = sensors[sid][1] + _SLOT * r
        pad = base == zero
        # a slot is found (the match count in a filled slot, else 0), force (3), pos (3)
        force = np.where(pad, zero, base + 1)  # (P, W)
        pos = np.where(pad[..., None], zero, base[..., None] + np.arange(4, 7))  # (P, W, 3)
        found = np.array([s[1] for s in sensors])
        # one gather reads all of them: [force (P W) | pos (P W 3) | slot (P W) | found (S)]
        gather = np.concatenate([force.ravel(), pos.ravel(), base.ravel(), found])
        pw = base.size
        return {"model": m, "sensors": sensors, "gather": gather, "shape": base.shape,
                "cuts": (pw, 4 * pw, 5 * pw), "limit": np.array([s[2] for s in sensors]),
                "per_pair": np.eye(len(slots))[[s[0] for s in sensors]],  # (S, P)
                "index": {name: i for i, name in enumerate(self.pairs)}, "buf": np.zeros((n, zero + 1))}

    def index(self, name: str) -> int:
        """The column of pair `name` in `ContactReading.totals`."""
        return list(self.pairs).index(name)

    def read(self, stepper: BatchStepper) -> ContactReading:
        """Every pair's contacts after the last step: {name: Contacts}, made when asked for."""
        m, n = stepper.model, stepper.num_envs
        lay = self._layout
        if lay is None or lay["model"] is not m or lay["buf"].shape[0] != n:
            lay = self._layout = self._build(m, n)
        buf = lay["buf"]
        buf[:, :-1] = stepper.view("sensordata")  # and a 0 for the empty slots to read
        g = buf.take(lay["gather"], axis=1)
        a, b, c = lay["cuts"]
        p, w = lay["shape"]
        force, pos = g[:, :a].reshape(n, p, w), g[:, a:b].reshape(n, p, w, 3)  # (N, P, W), (N, P, W, 3)
        slot = g[:, b:c].reshape(n, p, w)  # > 0 where the slot holds a contact
        found = g[:, c:]  # (N, S): contacts per sensor
        over = found > lay["limit"]
        valid = None
        if np.count_nonzero(over):
            force, pos, valid = self._overflow(stepper, lay, over, force, pos, slot > 0)
        return ContactReading(lay, force, pos, slot, valid, found)

    def _overflow(self, stepper, lay, over, force, pos, valid):
        """Widen the slots and fill the envs whose sensors overflowed from their `MjData`."""
        lists: dict[tuple[int, int], list] = {}  # (env, pair) -> [(forces, points) per sensor]
        for i in np.flatnonzero(over.any(1)):
            d = stepper.datas[i]
            for p in {lay["sensors"][s][0] for s in np.flatnonzero(over[i])}:
                lists[i, p] = [contact_forces(stepper.model, d, s[3], s[4])[:2] for s in lay["sensors"] if s[0] == p]
        width = max(force.shape[2], max(sum(len(f) for f, _ in v) for v in lists.values()))
        grow = width - force.shape[2]
        force = np.pad(force, ((0, 0), (0, 0), (0, grow)))
        pos = np.pad(pos, ((0, 0), (0, 0), (0, grow), (0, 0)))
        valid = np.pad(valid, ((0, 0), (0, 0), (0, grow)))
        for (i, p), per_sensor in lists.items():
            f = np.concatenate([f for f, _ in per_sensor])
            force[i, p], pos[i, p], valid[i, p] = 0.0, 0.0, False
            force[i, p, :len(f)], pos[i, p, :len(f)] = f, np.concatenate([x for _, x in per_sensor])
            valid[i, p, :len(f)] = True
        return force, pos, valid
