//! ipc-limit: the bare iceoryx2 round trip with the loop's own payloads.
//!
//! The measuring side publishes a [`PlantState`] (280 B) stamped with step k, the echo process
//! answers with a [`ControlCommand`] (192 B) carrying step k, and the measuring side records the
//! round-trip time RTT_k = t_receive - t_send on CLOCK_MONOTONIC. Nothing else happens per round
//! trip, so RTT is the floor under the closed loop's turnaround on this host with the chosen
//! wait strategy and core placement. The echo side is this same binary, re-executed with the
//! hidden `hil bench --ipc-echo RUN_ID` option.

use std::fmt::Debug;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use hdrhistogram::Histogram;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use shm_schema::{ControlCommand, Header, PlantState, ServiceNames};

use super::hist;
use super::host::mono_ns;

/// The wait strategy of both sides of the ping-pong.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wait {
    /// Busy poll.
    Spin,
    /// Poll with sched_yield between polls.
    Yield,
    /// Block on an event the peer notifies after each send.
    Event,
}

impl Wait {
    /// Command-line name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Spin => "spin",
            Self::Yield => "yield",
            Self::Event => "event",
        }
    }

    /// Parses the command-line name.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "spin" => Some(Self::Spin),
            "yield" => Some(Self::Yield),
            "event" => Some(Self::Event),
            _ => None,
        }
    }

    #[inline]
    fn idle(self, listener: &Listener<ipc::Service>) {
        match self {
            Self::Spin => std::hint::spin_loop(),
            Self::Yield => std::thread::yield_now(),
            Self::Event => {
                // The timeout only bounds the wait so that a vanished peer is noticed; the data
                // check that follows decides.
                let _ = listener.timed_wait(|_| {}, Duration::from_millis(50));
            }
        }
    }
}

/// Step value that tells the echo process to exit.
const STOP_STEP: u64 = u64::MAX;

fn ie<E: Debug>(what: &'static str) -> impl FnOnce(E) -> anyhow::Error {
    move |e| anyhow::anyhow!("{what}: {e:?}")
}

fn service_name(s: &str) -> Result<ServiceName> {
    ServiceName::new(s).map_err(ie("service name"))
}

/// The four services of one ping-pong run, created by the measuring side.
struct Services {
    state: PubSubFactory<ipc::Service, PlantState, ()>,
    command: PubSubFactory<ipc::Service, ControlCommand, ()>,
    state_event: iceoryx2::service::port_factory::event::PortFactory<ipc::Service>,
    command_event: iceoryx2::service::port_factory::event::PortFactory<ipc::Service>,
}

fn services(node: &Node<ipc::Service>, names: &ServiceNames, create: bool) -> Result<Services> {
    let state = node
        .service_builder(&service_name(&names.state)?)
        .publish_subscribe::<PlantState>()
        .max_publishers(1)
        .max_subscribers(1)
        .history_size(0)
        .subscriber_max_buffer_size(2);
    let command = node
        .service_builder(&service_name(&names.command)?)
        .publish_subscribe::<ControlCommand>()
        .max_publishers(1)
        .max_subscribers(1)
        .history_size(0)
        .subscriber_max_buffer_size(2);
    let sev = node
        .service_builder(&service_name(&names.state_event)?)
        .event();
    let cev = node
        .service_builder(&service_name(&names.command_event)?)
        .event();
    Ok(if create {
        Services {
            state: state.create().map_err(ie("state service"))?,
            command: command.create().map_err(ie("command service"))?,
            state_event: sev.create().map_err(ie("state event service"))?,
            command_event: cev.create().map_err(ie("command event service"))?,
        }
    } else {
        Services {
            state: state.open().map_err(ie("state service"))?,
            command: command.open().map_err(ie("command service"))?,
            state_event: sev.open().map_err(ie("state event service"))?,
            command_event: cev.open().map_err(ie("command event service"))?,
        }
    })
}

fn node() -> Result<Node<ipc::Service>> {
    set_log_level(LogLevel::Error);
    NodeBuilder::new()
        .create::<ipc::Service>()
        .map_err(ie("creating the iceoryx2 node"))
}

/// Pins the calling thread to the `index`-th allowed core; returns the core id if it worked.
pub fn pin(index: Option<usize>) -> Option<usize> {
    let index = index?;
    let cores = core_affinity::get_core_ids()?;
    let core = cores.get(index)?;
    core_affinity::set_for_current(*core).then_some(core.id)
}

/// How the ping-pong was placed and paced.
#[derive(Debug, Clone, Copy)]
pub struct Placement {
    /// Wait strategy of both sides.
    pub wait: Wait,
    /// Core index of the measuring side.
    pub ping_core: Option<usize>,
    /// Core index of the echo side.
    pub echo_core: Option<usize>,
}

/// The echo side: answers every state with a command of the same step until told to stop or
/// until the measuring side goes away. Runs in the re-executed child.
pub fn echo(run_id: &str, wait: Wait, core: Option<usize>) -> Result<()> {
    pin(core);
    let names = ServiceNames::for_run(run_id).map_err(anyhow::Error::msg)?;
    let node = node()?;
    let deadline = Instant::now() + Duration::from_secs(10);
    let svc = loop {
        match services(&node, &names, false) {
            Ok(s) => break s,
            Err(e) if Instant::now() > deadline => return Err(e).context("echo side"),
            Err(_) => std::thread::sleep(Duration::from_millis(5)),
        }
    };
    let sub = svc
        .state
        .subscriber_builder()
        .create()
        .map_err(ie("state subscriber"))?;
    let publ = svc
        .command
        .publisher_builder()
        .create()
        .map_err(ie("command publisher"))?;
    let notifier = svc
        .command_event
        .notifier_builder()
        .create()
        .map_err(ie("notifier"))?;
    let listener = svc
        .state_event
        .listener_builder()
        .create()
        .map_err(ie("listener"))?;
    let mut idle: u64 = 0;
    loop {
        match sub.receive().map_err(ie("receive state"))? {
            Some(s) => {
                idle = 0;
                let step = s.header.step;
                drop(s);
                if step == STOP_STEP {
                    return Ok(());
                }
                let mut cmd = ControlCommand {
                    header: Header::new(step, 0),
                    ..ControlCommand::default()
                };
                cmd.header.send_time_ns = mono_ns();
                publ.send_copy(cmd).map_err(ie("send command"))?;
                if wait == Wait::Event {
                    notifier.notify().map_err(ie("notify"))?;
                }
            }
            None => {
                idle += 1;
                if idle % 100_000 == 0 && svc.state.dynamic_config().number_of_publishers() == 0 {
                    return Ok(());
                }
                wait.idle(&listener);
            }
        }
    }
}

/// RTT histogram of one ping-pong run.
pub struct PingPong {
    /// Round-trip times, ns.
    pub rtt: Histogram<u64>,
    /// Measured round trips per second of wall time.
    pub round_trips_per_s: f64,
    /// Where and how it ran.
    pub placement: Placement,
    /// Core id of the measuring side, if pinning worked.
    pub ping_core_id: Option<usize>,
    /// Wall time of the measured round trips.
    pub elapsed: Duration,
}

struct Reaper(Child);

impl Drop for Reaper {
    fn drop(&mut self) {
        // The child exits on the stop sample or when our publisher goes away; kill only if it
        // is still there, then reap it so that iceoryx2 does not see a zombie as alive.
        if let Ok(None) = self.0.try_wait() {
            std::thread::sleep(Duration::from_millis(50));
            if let Ok(None) = self.0.try_wait() {
                let _ = self.0.kill();
            }
        }
        let _ = self.0.wait();
    }
}

/// Runs `warmup + rounds` round trips against an echo process spawned from `exe`.
pub fn ping_pong(
    exe: &std::path::Path,
    placement: Placement,
    warmup: u64,
    rounds: u64,
) -> Result<PingPong> {
    let run_id = format!("bench-ipc-{}", std::process::id());
    let names = ServiceNames::for_run(&run_id).map_err(anyhow::Error::msg)?;
    let node = node()?;
    let svc = services(&node, &names, true).context("creating the ping-pong services")?;
    let publ = svc
        .state
        .publisher_builder()
        .create()
        .map_err(ie("state publisher"))?;
    let sub = svc
        .command
        .subscriber_builder()
        .create()
        .map_err(ie("command subscriber"))?;
    let notifier = svc
        .state_event
        .notifier_builder()
        .create()
        .map_err(ie("notifier"))?;
    let listener = svc
        .command_event
        .listener_builder()
        .create()
        .map_err(ie("listener"))?;

    let mut cmd = Command::new(exe);
    cmd.args([
        "bench",
        "--ipc-echo",
        &run_id,
        "--wait",
        placement.wait.as_str(),
    ])
    .stdin(Stdio::null())
    .stdout(Stdio::null())
    .stderr(Stdio::inherit());
    if let Some(c) = placement.echo_core {
        cmd.args(["--echo-core", &c.to_string()]);
    }
    let mut child = Reaper(
        cmd.spawn()
            .with_context(|| format!("spawning {}", exe.display()))?,
    );

    let deadline = Instant::now() + Duration::from_secs(10);
    while svc.state.dynamic_config().number_of_subscribers() < 1
        || svc.command.dynamic_config().number_of_publishers() < 1
    {
        if let Ok(Some(st)) = child.0.try_wait() {
            bail!("the echo process exited before connecting ({st})");
        }
        if Instant::now() > deadline {
            bail!("the echo process did not connect within 10 s");
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let ping_core_id = pin(placement.ping_core);

    let mut rtt = hist::new_ns();
    let mut t_start = Instant::now();
    for k in 0..warmup + rounds {
        if k == warmup {
            t_start = Instant::now();
        }
        let mut state = PlantState {
            header: Header::new(k, 0),
            ..PlantState::default()
        };
        let t0 = mono_ns();
        state.header.send_time_ns = t0;
        publ.send_copy(state).map_err(ie("send state"))?;
        if placement.wait == Wait::Event {
            notifier.notify().map_err(ie("notify"))?;
        }
        let mut polls: u64 = 0;
        loop {
            if let Some(c) = sub.receive().map_err(ie("receive command"))? {
                if c.header.step == k {
                    break;
                }
                continue;
            }
            polls += 1;
            if polls % 1_000_000 == 0 {
                if let Ok(Some(st)) = child.0.try_wait() {
                    bail!("the echo process exited during the ping-pong ({st})");
                }
            }
            placement.wait.idle(&listener);
        }
        let t1 = mono_ns();
        if k >= warmup {
            hist::record(&mut rtt, t1 - t0);
        }
    }
    let elapsed = t_start.elapsed();
    let stop = PlantState {
        header: Header::new(STOP_STEP, 0),
        ..PlantState::default()
    };
    publ.send_copy(stop).map_err(ie("send stop"))?;
    if placement.wait == Wait::Event {
        notifier.notify().map_err(ie("notify"))?;
    }
    drop(child);
    Ok(PingPong {
        round_trips_per_s: rounds as f64 / elapsed.as_secs_f64().max(1e-9),
        rtt,
        placement,
        ping_core_id,
        elapsed,
    })
}
