"""Attach to a hil run as its controller or as an observer, over iceoryx2 0.10.

The plant owns time: at step k it publishes PlantState k and waits for the ControlCommand
answering k (header.step == k). A Controller here receives each state, hands it to the user's
function and sends the command back; an Observer only receives. Both read what they need from
the run's connection file (written by the plant: service names, payload type names, the
publish-subscribe settings and the iceoryx2 root path and prefix, which are private to the
user), so nothing of the plant's configuration rule is repeated here.
"""

import ctypes
import json
import os
import time
from pathlib import Path

import iceoryx2 as iox2

from . import hil_wire as wire

# How long one blocking wait lasts before the plant's liveness is looked at again, s.
_WAIT_SLICE_S = 0.01
# Polls between two clock reads while polling a subscriber.
_POLLS_PER_CLOCK_READ = 16
# How often, at most, a waiting client checks that the plant is still there, s.
_LIVENESS_PERIOD_S = 0.1


class ConnectionError_(RuntimeError):
    """The run could not be attached to (no connection file, incompatible versions, ports)."""


class PlantGone(Exception):
    """The plant's publisher is gone: the run ended (or the plant died)."""


class Connection:
    """The contents of a run's connection.json."""

    def __init__(self, data: dict, path: Path):
        self.path = path
        self.data = data
        self.run_id = data["run_id"]
        self.run_tag = int(data["run_tag"])
        self.pacing = data["pacing"]
        self.total_steps = int(data["total_steps"])
        self.services = data["services"]
        self.pubsub = data["pubsub"]
        self.iceoryx2 = data["iceoryx2"]
        if data["schema_version"] != wire.SCHEMA_VERSION:
            raise ConnectionError_(
                f"{path}: the plant runs wire contract v{data['schema_version']}, these "
                f"bindings are v{wire.SCHEMA_VERSION}; regenerate them with `hil bindings`"
            )
        for key, cls in (("plant_state", wire.PlantState), ("control_command", wire.ControlCommand)):
            if data["type_names"][key] != cls.TYPE_NAME or data["sizes"][key] != cls.SIZE:
                raise ConnectionError_(
                    f"{path}: {key} is {data['type_names'][key]} ({data['sizes'][key]} bytes), "
                    f"these bindings have {cls.TYPE_NAME} ({cls.SIZE} bytes)"
                )
        if wire.run_tag(self.run_id) != self.run_tag:
            raise ConnectionError_(f"{path}: run tag {self.run_tag:#x} is not the run id's")

    @classmethod
    def read(cls, path, timeout_s: float = 0.0) -> "Connection":
        """Reads a connection file, waiting up to timeout_s for the plant to write it."""
        path = Path(path)
        end = time.monotonic() + timeout_s
        while True:
            try:
                return cls(json.loads(path.read_text()), path)
            except FileNotFoundError:
                if time.monotonic() >= end:
                    raise ConnectionError_(
                        f"{path}: no connection file (is `hil run --controller external` "
                        "running with this run directory?)"
                    ) from None
                time.sleep(0.05)

    @classmethod
    def for_run(cls, run_id: str, runs_dir="runs", timeout_s: float = 0.0) -> "Connection":
        """The connection file of run_id in its default run directory (runs/<run id>)."""
        wire.validate_run_id(run_id)
        return cls.read(Path(runs_dir) / run_id / "connection.json", timeout_s)

    def config(self):
        """The iceoryx2 configuration the plant uses: its root path and shared-memory prefix."""
        c = iox2.config.default()
        g = c.global_cfg
        g.root_path = iox2.Path.new(self.iceoryx2["root_path"])
        g.prefix = iox2.FileName.new(self.iceoryx2["prefix"])
        return c


def _copy(sample, cls):
    value = cls()
    ctypes.memmove(ctypes.byref(value), sample.payload_ptr, ctypes.sizeof(cls))
    sample.delete()
    return value


class _Port:
    """A node and the run's state subscriber; the Controller adds the command side."""

    def __init__(self, conn: Connection, role: str, wait: str):
        if wait == "auto":
            wait = "event" if conn.pacing == "realtime" else "yield"
        if wait not in ("event", "yield", "spin"):
            raise ValueError(f"wait '{wait}': allowed auto, event, yield or spin")
        self.conn = conn
        self.wait = wait
        self.skipped = 0
        self.foreign = 0
        self._last_step = None
        self._next_liveness = 0.0
        iox2.set_log_level(iox2.LogLevel.Error)
        name = iox2.NodeName.new(f"hil-ext-{role}-{os.getpid()}-{conn.run_id}"[:128])
        self.node = (
            iox2.NodeBuilder.new()
            .name(name)
            .config(conn.config())
            .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
            .create(iox2.ServiceType.Ipc)
        )
        s = conn.services
        self.state_event = self._event(s["state_event"])
        self.listener = (
            self.state_event.listener_builder().create() if wait == "event" else None
        )
        self.state_service = self._pubsub(
            s["state"], wire.PlantState, conn.pubsub["state_max_subscribers"]
        )
        self.subscriber = (
            self.state_service.subscriber_builder()
            .buffer_size(conn.pubsub["subscriber_max_buffer_size"])
            .create()
        )

    def _event(self, name):
        return self.node.service_builder(iox2.ServiceName.new(name)).event().open_or_create()

    def _pubsub(self, name, cls, max_subscribers):
        p = self.conn.pubsub
        return (
            self.node.service_builder(iox2.ServiceName.new(name))
            .publish_subscribe(cls)
            .max_publishers(p["max_publishers"])
            .max_subscribers(max_subscribers)
            .subscriber_max_buffer_size(p["subscriber_max_buffer_size"])
            .history_size(p["history_size"])
            .enable_safe_overflow(p["safe_overflow"])
            .open_or_create()
        )

    def plant_present(self) -> bool:
        """True while the plant's state publisher exists (dead nodes are cleaned first)."""
        self.node.try_cleanup_dead_nodes()
        return self.state_service.dynamic_config.number_of_publishers >= 1

    def wait_for_plant(self, timeout_s: float = 30.0) -> None:
        """Waits until the plant's publisher exists."""
        end = time.monotonic() + timeout_s
        while not self.plant_present():
            if time.monotonic() >= end:
                raise ConnectionError_(
                    f"run {self.conn.run_id}: no plant publishing within {timeout_s} s"
                )
            time.sleep(0.01)

    def _pause(self) -> None:
        if self.wait == "event":
            self.listener.timed_wait(iox2.Duration.from_secs_f64(_WAIT_SLICE_S))
            # Drain what arrived meanwhile so a stale notification does not wake the next wait.
            self.listener.try_wait()
        elif self.wait == "yield":
            os.sched_yield()

    def receive(self, timeout_s: float = None):
        """The newest state after the last one received, or None after timeout_s (None: wait
        as long as the plant is there). Raises PlantGone once the plant's publisher is gone."""
        end = None if timeout_s is None else time.monotonic() + timeout_s
        polls = 0
        while True:
            newest = None
            while True:
                sample = self.subscriber.receive()
                if sample is None:
                    break
                s = _copy(sample, wire.PlantState)
                h = s.header
                if h.schema_version != wire.SCHEMA_VERSION or h.run_tag != self.conn.run_tag:
                    self.foreign += 1
                    continue
                if self._last_step is not None and h.step <= self._last_step:
                    self.skipped += 1
                    continue
                if newest is not None:
                    self.skipped += 1
                newest = s
            if newest is not None:
                self._last_step = newest.header.step
                return newest
            polls += 1
            if self.wait == "event" or polls >= _POLLS_PER_CLOCK_READ:
                polls = 0
                now = time.monotonic()
                if end is not None and now >= end:
                    return None
                if now >= self._next_liveness:
                    self._next_liveness = now + _LIVENESS_PERIOD_S
                    if not self.plant_present():
                        raise PlantGone(f"run {self.conn.run_id}: the plant is gone")
            self._pause()


class Observer(_Port):
    """Receives the run's states without answering (the state service takes one observer
    beside the controller)."""

    def __init__(self, conn: Connection, wait: str = "event"):
        super().__init__(conn, "observer", wait)


class Controller(_Port):
    """Closes the loop: receives PlantState k, sends the ControlCommand answering k."""

    def __init__(self, conn: Connection, wait: str = "auto"):
        super().__init__(conn, "controller", wait)
        s = conn.services
        self.command_event = self._event(s["command_event"])
        self.command_service = self._pubsub(
            s["command"], wire.ControlCommand, conn.pubsub["command_max_subscribers"]
        )
        self.publisher = self.command_service.publisher_builder().create()
        self.notifier = self.command_event.notifier_builder().create()
        self._notify_plant = False
        self.steps = 0

    def wait_for_plant(self, timeout_s: float = 30.0) -> None:
        """Waits until the plant's publisher and subscriber exist, then notes whether the
        plant blocks on events (then every command is followed by a notification)."""
        end = time.monotonic() + timeout_s
        while True:
            self.node.try_cleanup_dead_nodes()
            pubs = self.state_service.dynamic_config.number_of_publishers
            subs = self.command_service.dynamic_config.number_of_subscribers
            if pubs >= 1 and subs >= 1:
                break
            if time.monotonic() >= end:
                raise ConnectionError_(
                    f"run {self.conn.run_id}: the plant did not appear within {timeout_s} s"
                )
            time.sleep(0.001)
        self._notify_plant = self.command_event.dynamic_config.number_of_listeners >= 1

    def send(self, state, cmd) -> None:
        """Stamps cmd as the answer to state and publishes it."""
        h = cmd.header
        h.schema_version = wire.SCHEMA_VERSION
        h.run_tag = self.conn.run_tag
        h.step = state.header.step
        h.sim_time_s = state.header.sim_time_s
        h.send_time_ns = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
        sample = self.publisher.loan_uninit()
        sample = sample.write_payload(cmd)
        sample.send()
        if self._notify_plant:
            self.notifier.notify()
        self.steps += 1

    def run(self, control, on_step=None) -> int:
        """Answers every state with control(state) -> ControlCommand until the plant goes.
        Returns the number of commands sent."""
        self.wait_for_plant()
        try:
            while True:
                state = self.receive()
                self.send(state, control(state))
                if on_step is not None:
                    on_step(state)
        except PlantGone:
            return self.steps
