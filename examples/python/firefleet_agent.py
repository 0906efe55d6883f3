"""Fly one firefleet UAV from Python: the agent protocol (docs/protocol.md, version 1) behind
one call.

    import firefleet_agent as ff

    def control(obs):
        # obs.x[obs.id], obs.vx[obs.id], ... ; obs.cells (burning cells' centres, metres)
        return ux_mps2, uy_mps2

    ff.run(control)

`firefleet run --agent-cmd "python my_law.py"` starts the program once per UAV. `run` reads
the config from FIREFLEET_AGENT_CONFIG (and its token from descriptor 3), opens the world's iceoryx2 services, says hello, and
then, once per tick, hands `control` an `Observation` of the world's broadcast and sends back
what it returns (limited to the scenario's `vehicle.max_accel_mps2`, as firefleet's own flight
computer does). It exits with status 0 when the run is over, on SIGTERM, or when the
supervisor is gone; with a message and status 2 on a config or protocol mismatch.

Needs the `iceoryx2` bindings and numpy (`pip install -r examples/python/requirements.txt`).
"""

from __future__ import annotations

import ctypes
import json
import os
import signal
import sys
import time
from typing import Callable, NamedTuple

import numpy as np

import iceoryx2 as iox2

PROTOCOL_VERSION = 3
MAX_AGENTS = 1024
ALIVE_MASK_WORDS = 16
CONFIG_ENV = "FIREFLEET_AGENT_CONFIG"
#: Longest sleep between two checks of SIGTERM and of the supervisor (the protocol's bound).
LIVENESS_PERIOD_S = 0.5
#: How long to keep trying to open the world's services.
OPEN_TIMEOUT_S = 10.0
#: Bound on try_wait rounds per wake-up.
MAX_DRAIN_ROUNDS = 64
KIND_HELLO = 1
KIND_COMMAND = 2


# --- wire types (docs/protocol.md §3) -----------------------------------------------------


class CellIndex(ctypes.Structure):
    """A burning cell: column `ix` (+x, east), row `iy` (+y, north)."""

    _fields_ = [("ix", ctypes.c_uint32), ("iy", ctypes.c_uint32)]

    @staticmethod
    def type_name() -> str:
        return "firefleet.CellIndex.v1"


class VehicleState(ctypes.Structure):
    _fields_ = [
        ("x_m", ctypes.c_double),
        ("y_m", ctypes.c_double),
        ("vx_mps", ctypes.c_double),
        ("vy_mps", ctypes.c_double),
        ("heading_rad", ctypes.c_double),
        ("speed_mps", ctypes.c_double),
        ("omega_radps", ctypes.c_double),
    ]


class FrontEllipse(ctypes.Structure):
    _fields_ = [
        ("xc_m", ctypes.c_double),
        ("yc_m", ctypes.c_double),
        ("e_m", ctypes.c_double),
        ("f_m", ctypes.c_double),
        ("alpha_rad", ctypes.c_double),
        ("valid", ctypes.c_uint32),
        ("_pad", ctypes.c_uint32),
    ]


class WorldToAgentHeader(ctypes.Structure):
    _fields_ = [
        ("protocol_version", ctypes.c_uint32),
        ("agents", ctypes.c_uint32),
        ("tick", ctypes.c_uint64),
        ("sim_time_s", ctypes.c_double),
        ("published_ns", ctypes.c_uint64),
        ("done", ctypes.c_uint32),
        ("epoch", ctypes.c_uint32),
        ("alive", ctypes.c_uint64 * ALIVE_MASK_WORDS),
        ("front", FrontEllipse),
        ("cells_truncated", ctypes.c_uint64),
        ("vehicles", VehicleState * MAX_AGENTS),
        ("tank_capacity_cells", ctypes.c_uint32),
        ("_pad2", ctypes.c_uint32),
        ("tank_left_cells", ctypes.c_uint32 * MAX_AGENTS),
    ]

    @staticmethod
    def type_name() -> str:
        return "firefleet.WorldToAgentHeader.v3"


class HeardVehicle(ctypes.Structure):
    """One element of the views slice: a state as heard, and the tick it was sent at."""

    _fields_ = [("state", VehicleState), ("heard_tick", ctypes.c_uint64)]

    @staticmethod
    def type_name() -> str:
        return "firefleet.HeardVehicle.v1"


class ViewsHeader(ctypes.Structure):
    _fields_ = [("tick", ctypes.c_uint64), ("epoch", ctypes.c_uint32), ("agents", ctypes.c_uint32)]

    @staticmethod
    def type_name() -> str:
        return "firefleet.ViewsHeader.v1"


class AgentToWorld(ctypes.Structure):
    _fields_ = [
        ("agent_id", ctypes.c_uint32),
        ("incarnation", ctypes.c_uint32),
        ("protocol_version", ctypes.c_uint32),
        ("kind", ctypes.c_uint32),
        ("token", ctypes.c_uint64),
        ("tick", ctypes.c_uint64),
        ("ux_mps2", ctypes.c_double),
        ("uy_mps2", ctypes.c_double),
        ("received_ns", ctypes.c_uint64),
        ("sent_ns", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name() -> str:
        return "firefleet.AgentToWorld.v1"


assert ctypes.sizeof(CellIndex) == 8 and ctypes.alignment(CellIndex) == 4
assert ctypes.sizeof(VehicleState) == 56
assert ctypes.sizeof(WorldToAgentHeader) == 61672
assert ctypes.alignment(WorldToAgentHeader) == 8
assert WorldToAgentHeader.vehicles.offset == 224
assert WorldToAgentHeader.tank_capacity_cells.offset == 57568
assert WorldToAgentHeader.tank_left_cells.offset == 57576
assert ctypes.sizeof(AgentToWorld) == 64 and ctypes.alignment(AgentToWorld) == 8
assert ctypes.sizeof(HeardVehicle) == 64 and ctypes.sizeof(ViewsHeader) == 16


# --- what the control law sees ------------------------------------------------------------


class Front(NamedTuple):
    """The fitted fire front (track task). `valid` False: no front is known this tick."""

    xc_m: float
    yc_m: float
    e_m: float
    f_m: float
    alpha_rad: float
    valid: bool


class Observation:
    """One broadcast, as agent `id` sees it. Arrays are indexed by agent id (length N).

    id, tick, sim_time_s
    x, y, vx, vy         controlled points, metres and m/s (float64 arrays); the others'
                         as this UAV last heard them (see age_ticks), its own as it is
    age_ticks            int64 array: ticks since each was heard (0 = this tick; own = 0)
    heading, speed, omega  body heading (rad, from +x), speed (m/s), turn rate (rad/s)
    alive                bool array: False = that vehicle is flown by the world's failsafe
    cells                (M, 2) float64: the burning cells' centres, metres (suppress task),
                         in the broadcast's order; only those within scenario
                         ["sensing"]["range_m"] of this UAV when that is set (> 0)
    cells_ix             (M, 2) uint32: the same cells' column and row
    cells_truncated      burning cells the broadcast had no room for (normally 0)
    front                `Front` (track task)
    tank                 (cells left, capacity) of this UAV's tank; None: unlimited
    bases                (B, 2) float64: the refill bases, metres (scenario["bases"])
    scenario             the resolved scenario (dict: task, dt_s, terrain, vehicle, control…)
    task, cell_m         scenario["task"], scenario["terrain"]["cell_m"]
    """

    __slots__ = (
        "id",
        "tick",
        "sim_time_s",
        "x",
        "y",
        "vx",
        "vy",
        "heading",
        "speed",
        "omega",
        "alive",
        "age_ticks",
        "cells",
        "cells_ix",
        "cells_truncated",
        "front",
        "tank",
        "bases",
        "scenario",
        "task",
        "cell_m",
    )

    def __init__(self, **kw):
        for k, v in kw.items():
            setattr(self, k, v)

    @property
    def n(self) -> int:
        """Number of vehicles."""
        return len(self.x)

    def me(self) -> tuple[float, float, float, float]:
        """This agent's own (x, y, vx, vy)."""
        i = self.id
        return float(self.x[i]), float(self.y[i]), float(self.vx[i]), float(self.vy[i])


Control = Callable[[Observation], "tuple[float, float]"]


def observation(h: WorldToAgentHeader, cells_ptr: int, n_cells: int, agent_id: int,
                scenario: dict) -> Observation:
    """Copies what a broadcast says into an `Observation` (the sample can then be released)."""
    n = min(int(h.agents), MAX_AGENTS)
    vs = np.frombuffer(
        (ctypes.c_double * (7 * n)).from_address(ctypes.addressof(h.vehicles)), dtype=np.float64
    ).reshape(n, 7).copy()
    words = np.array(h.alive, dtype=np.uint64)
    ids = np.arange(n)
    alive = ((words[ids // 64] >> (ids % 64).astype(np.uint64)) & np.uint64(1)).astype(bool)
    cell_m = float(scenario["terrain"]["cell_m"])
    if n_cells > 0:
        ix = np.frombuffer(
            (ctypes.c_uint32 * (2 * n_cells)).from_address(cells_ptr), dtype=np.uint32
        ).reshape(n_cells, 2)
        # (ix + 0.5)·cell_m, as firefleet computes it.
        cells = (ix.astype(np.float64) + 0.5) * cell_m
        cells_ix = ix.copy()
    else:
        cells = np.empty((0, 2), dtype=np.float64)
        cells_ix = np.empty((0, 2), dtype=np.uint32)
    range_m = float(scenario.get("sensing", {}).get("range_m", 0.0))
    if range_m > 0.0 and len(cells) > 0:
        # The same test as firefleet's own agents: squared distance of the cell centres.
        dx = cells[:, 0] - vs[agent_id, 0]
        dy = cells[:, 1] - vs[agent_id, 1]
        kept = dx * dx + dy * dy <= range_m * range_m
        cells, cells_ix = cells[kept], cells_ix[kept]
    tank = None
    if h.tank_capacity_cells > 0:
        tank = (int(h.tank_left_cells[agent_id]), int(h.tank_capacity_cells))
    bases = np.array(
        [[float(b["x_m"]), float(b["y_m"])] for b in scenario.get("bases", [])],
        dtype=np.float64,
    ).reshape(-1, 2)
    f = h.front
    return Observation(
        id=agent_id,
        tick=int(h.tick),
        sim_time_s=float(h.sim_time_s),
        x=vs[:, 0],
        y=vs[:, 1],
        vx=vs[:, 2],
        vy=vs[:, 3],
        heading=vs[:, 4],
        speed=vs[:, 5],
        omega=vs[:, 6],
        alive=alive,
        age_ticks=np.zeros(n, dtype=np.int64),
        cells=cells,
        cells_ix=cells_ix,
        cells_truncated=int(h.cells_truncated),
        front=Front(f.xc_m, f.yc_m, f.e_m, f.f_m, f.alpha_rad, f.valid != 0),
        tank=tank,
        bases=bases,
        scenario=scenario,
        task=scenario["task"],
        cell_m=cell_m,
    )


def apply_views(obs: Observation, hv_ptr: int, n: int) -> None:
    """Replaces the broadcast's states with what this UAV heard: its row of the views
    (`docs/protocol.md` §3), `n` HeardVehicle at `hv_ptr`."""
    row = np.frombuffer((ctypes.c_double * (8 * n)).from_address(hv_ptr), dtype=np.float64)
    row = row.reshape(n, 8)
    heard_tick = row[:, 7].view(np.uint64).astype(np.int64)
    obs.x, obs.y, obs.vx, obs.vy = (row[:, k].copy() for k in range(4))
    obs.heading, obs.speed, obs.omega = (row[:, k].copy() for k in range(4, 7))
    obs.age_ticks = np.maximum(obs.tick - heard_tick, 0)


def clamp_accel(ux: float, uy: float, max_mps2: float) -> tuple[float, float]:
    """Scales (ux, uy) down to `max_mps2` (0 = no limit), keeping its direction."""
    n = float(np.hypot(ux, uy))  # libm's hypot, as firefleet's flight computer uses
    if max_mps2 > 0.0 and n > max_mps2:
        k = max_mps2 / n
        return ux * k, uy * k
    return ux, uy


def monotonic_ns() -> int:
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


# --- the protocol -------------------------------------------------------------------------


class ProtocolError(Exception):
    """The config or the world speaks something this module does not."""


def load_config(env: dict | None = None) -> dict:
    """FIREFLEET_AGENT_CONFIG, parsed and checked, with the token read from its descriptor.

    The token is not in the environment (any process of the user can read a process's
    environment in /proc): it comes once over the descriptor `token_fd` names, closed after
    the read. The process first makes itself non-dumpable, so that no other process of the
    user can read its memory or open its descriptors through /proc (docs/protocol.md §1).
    """
    env = os.environ if env is None else env
    try:
        ctypes.CDLL(None, use_errno=True).prctl(4, 0, 0, 0, 0)  # PR_SET_DUMPABLE, 0
    except (OSError, AttributeError):
        pass
    text = env.get(CONFIG_ENV)
    if not text:
        raise ProtocolError(f"{CONFIG_ENV} is not set: this program is started by `firefleet run --agent-cmd`")
    try:
        cfg = json.loads(text)
    except json.JSONDecodeError as e:
        raise ProtocolError(f"{CONFIG_ENV}: {e}") from None
    if cfg.get("protocol_version") != PROTOCOL_VERSION:
        raise ProtocolError(
            f"protocol version {cfg.get('protocol_version')} in the config, this agent speaks {PROTOCOL_VERSION}"
        )
    for key in ("ipc", "services", "agent_id", "incarnation", "token_fd", "supervisor_pid", "scenario"):
        if key not in cfg:
            raise ProtocolError(f"{CONFIG_ENV}: no `{key}`")
    if not 0 <= cfg["agent_id"] < min(cfg["scenario"]["agents"], MAX_AGENTS):
        raise ProtocolError(f"agent id {cfg['agent_id']} is out of range for {cfg['scenario']['agents']} agents")
    fd = int(cfg.pop("token_fd"))
    try:
        with os.fdopen(fd, "rb", closefd=True) as f:
            line = f.read(32)
        cfg["token"] = int(line.strip())
    except (OSError, ValueError):
        raise ProtocolError(f"token_fd {fd} does not hold a token") from None
    return cfg


class Agent:
    """One attached agent: the four ports and the message it sends. `run` is the usual entry."""

    def __init__(self, cfg: dict):
        self.cfg = cfg
        self.id = int(cfg["agent_id"])
        self.scenario = cfg["scenario"]
        self.max_accel = float(self.scenario.get("vehicle", {}).get("max_accel_mps2", 0.0))
        self.parent = int(cfg["supervisor_pid"])
        self.terminated = False
        iox2.set_log_level_from_env_or(iox2.LogLevel.Warn)
        config = iox2.config.default()
        config.global_cfg.prefix = iox2.FileName.new(cfg["ipc"]["prefix"])
        config.global_cfg.root_path = iox2.Path.new(cfg["ipc"]["root_path"])
        # SIGTERM is ours (Python's handler), not iceoryx2's.
        self.node = (
            iox2.NodeBuilder.new()
            .name(iox2.NodeName.new(f"agent-{self.id}"))
            .config(config)
            .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
            .create(iox2.ServiceType.Ipc)
        )
        s = cfg["services"]
        bc = self._open(
            lambda: self.node.service_builder(iox2.ServiceName.new(s["broadcast"]))
            .publish_subscribe(iox2.Slice[CellIndex])
            .user_header(WorldToAgentHeader)
            .open(),
            "broadcast",
        )
        bc_ev = self._open(
            lambda: self.node.service_builder(iox2.ServiceName.new(s["broadcast_event"])).event().open(),
            "broadcast_event",
        )
        cmd = self._open(
            lambda: self.node.service_builder(iox2.ServiceName.new(s["command"]))
            .publish_subscribe(AgentToWorld)
            .open(),
            "command",
        )
        cmd_ev = self._open(
            lambda: self.node.service_builder(iox2.ServiceName.new(s["command_event"])).event().open(),
            "command_event",
        )
        self.subscriber = bc.subscriber_builder().create()
        self.listener = bc_ev.listener_builder().create()
        self.publisher = cmd.publisher_builder().create()
        self.notifier = cmd_ev.notifier_builder().create()
        self._services = (bc, bc_ev, cmd, cmd_ev)
        # An imperfect radio (range limit, comm faults): the others' states come from our row
        # of the views the world sends just before each broadcast.
        self.views = None
        if cfg.get("views"):
            vs = self._open(
                lambda: self.node.service_builder(
                    iox2.ServiceName.new(s.get("views", "firefleet/world_to_agent/views"))
                )
                .publish_subscribe(iox2.Slice[HeardVehicle])
                .user_header(ViewsHeader)
                .open(),
                "views",
            )
            self.views = vs.subscriber_builder().create()
            self._services += (vs,)
        self.msg = AgentToWorld(
            agent_id=self.id,
            incarnation=int(cfg["incarnation"]),
            protocol_version=PROTOCOL_VERSION,
            token=int(cfg["token"]),
        )

    def _open(self, open_fn, what: str):
        # The services exist before we start; retry briefly anyway (bounded).
        t0 = time.monotonic()
        while True:
            try:
                return open_fn()
            except Exception as e:  # iceoryx2's open errors
                if time.monotonic() - t0 > OPEN_TIMEOUT_S or not self.parent_alive():
                    raise ProtocolError(f"cannot open the `{what}` service: {e!r}") from None
                time.sleep(0.02)

    def parent_alive(self) -> bool:
        return os.getppid() == self.parent

    def send(self, kind: int, tick: int, ux: float, uy: float, received_ns: int) -> None:
        m = self.msg
        m.kind = kind
        m.tick = tick
        m.ux_mps2 = ux
        m.uy_mps2 = uy
        m.received_ns = received_ns
        m.sent_ns = monotonic_ns()
        self.publisher.send_copy(m)
        self.notifier.notify()

    def hello(self) -> None:
        self.send(KIND_HELLO, 0, 0.0, 0.0, 0)

    def wait(self, timeout) -> None:
        """Sleeps until a broadcast is announced or `timeout` passes. A signal (SIGTERM, the
        SIGCONT that ends a hang fault) interrupts the wait: that is a wake-up like any."""
        try:
            self.listener.timed_wait(timeout)
        except iox2.ListenerWaitError as e:
            if "InterruptSignal" not in str(e):
                raise

    def try_wait(self) -> int:
        """Takes the pending events without blocking; returns how many there were."""
        while True:
            try:
                return len(self.listener.try_wait())
            except iox2.ListenerWaitError as e:
                if "InterruptSignal" not in str(e):
                    raise

    def newest_sample(self):
        """Takes every pending event (until a try_wait finds none: iceoryx2 0.10 can lose a
        wake-up otherwise) and every pending sample; returns the newest, the others released."""
        latest = None
        for _ in range(MAX_DRAIN_ROUNDS):
            events = self.try_wait()
            # The world lets a subscriber hold one sample at a time: release before receiving.
            for _ in range(MAX_DRAIN_ROUNDS):
                if not self.subscriber.has_samples():
                    break
                if latest is not None:
                    latest.delete()
                    latest = None
                latest = self.subscriber.receive()
            if events == 0:
                break
        return latest

    def read_views(self, obs: Observation, epoch: int) -> bool:
        """Our row of the views for `obs.tick`, applied to `obs`; False if none arrived."""
        found = False
        for _ in range(MAX_DRAIN_ROUNDS):
            if not self.views.has_samples():
                break
            v = self.views.receive()
            try:
                vh = v.user_header().contents
                m = int(vh.agents)
                ok = (int(vh.tick), int(vh.epoch)) == (obs.tick, epoch) and m == obs.n
                if ok and int(v.header.number_of_elements) == m * m:
                    ptr = v.payload_ptr + self.id * m * ctypes.sizeof(HeardVehicle)
                    apply_views(obs, ptr, m)
                    found = True
            finally:
                v.delete()
        return found

    def close(self) -> None:
        ports = [self.publisher, self.notifier, self.subscriber, self.listener]
        if self.views is not None:
            ports.append(self.views)
        for port in ports:
            port.delete()
        self._services = ()
        self.node = None

    def loop(self, control: Control) -> int:
        """Answers every broadcast with `control`'s command until the run is over. Returns the
        exit status."""
        self.hello()
        hello_at = time.monotonic()
        last_tick = None
        wait = iox2.Duration.from_secs_f64(LIVENESS_PERIOD_S)
        while True:
            if self.terminated:
                return 0
            if last_tick is None and time.monotonic() - hello_at >= LIVENESS_PERIOD_S:
                # A hello the world could not place yet (it came before the supervisor's
                # report of our process) is not lost: say it again until the first broadcast.
                self.hello()
                hello_at = time.monotonic()
            self.wait(wait)
            if self.terminated or not self.parent_alive():
                return 0
            sample = self.newest_sample()
            if sample is None:
                continue
            received_ns = monotonic_ns()
            try:
                h = sample.user_header().contents
                if h.done != 0:
                    return 0
                if h.protocol_version != PROTOCOL_VERSION:
                    raise ProtocolError(
                        f"the world broadcasts protocol version {h.protocol_version}, this agent speaks {PROTOCOL_VERSION}"
                    )
                tick = int(h.tick)
                # A restored world broadcasts ticks again: a tick is new when (epoch, tick) is.
                if (int(h.epoch), tick) == last_tick:
                    continue
                # The cell count is the sample header's number_of_elements: the 0.10.0
                # bindings' `sample.payload()` Slice reports the length in bytes.
                n_cells = int(sample.header.number_of_elements)
                obs = observation(h, sample.payload_ptr, n_cells, self.id, self.scenario)
                epoch = int(h.epoch)
            finally:
                sample.delete()
            last_tick = (epoch, tick)
            if self.views is not None and not self.read_views(obs, epoch):
                # Never fly on what the radio did not deliver: the world's deadline policy
                # takes over for this tick.
                print(f"firefleet_agent {self.id}: no views for tick {tick}", file=sys.stderr)
                continue
            ux, uy = control(obs)
            ux, uy = clamp_accel(float(ux), float(uy), self.max_accel)
            self.send(KIND_COMMAND, tick, ux, uy, received_ns)


def run(control: Control) -> None:
    """Flies this process's UAV with `control(obs) -> (ux_mps2, uy_mps2)`; never returns."""
    agent = None

    def on_term(_sig, _frame):
        if agent is not None:
            agent.terminated = True
        else:
            sys.exit(0)

    signal.signal(signal.SIGTERM, on_term)
    signal.signal(signal.SIGINT, on_term)
    try:
        cfg = load_config()
        agent = Agent(cfg)
        status = agent.loop(control)
        agent.close()
    except ProtocolError as e:
        print(f"firefleet_agent: {e}", file=sys.stderr)
        status = 2
    sys.stdout.flush()
    sys.exit(status)
