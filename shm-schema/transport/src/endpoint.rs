//! The two ends of a run's shared-memory link.
//!
//! Each run has four iceoryx2 services named by [`ServiceNames::for_run`]: the plant publishes
//! [`PlantState`] on `state` and notifies `state_event`; the controller publishes
//! [`ControlCommand`] on `command` and notifies `command_event`. A subscriber cannot be attached
//! to a wait set in iceoryx2 0.10, hence the paired event services for blocking waits. A sample
//! sent before the peer's subscriber exists is dropped, so both sides wait for the peer's ports
//! ([`Duplex::wait_for_peer`]) before step 0, and every sample is matched on `header.step`.

use std::fmt::Debug;
use std::time::Duration;

use iceoryx2::node::NodeView;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};
use shm_schema::{ControlCommand, PlantState, ServiceNames};

use crate::clock::now_ns;
use crate::signal::termination_signal;
use crate::userconf::user_config;
use crate::{TransportError, WaitStrategy};

/// Attempts of `open_or_create` before giving up: a crashed run can leave a half-made service
/// that another node is cleaning concurrently, which settles within milliseconds.
const OPEN_ATTEMPTS: u32 = 12;
/// First back-off between attempts; doubled on each retry up to [`OPEN_BACKOFF_MAX`].
const OPEN_BACKOFF_FIRST: Duration = Duration::from_millis(1);
const OPEN_BACKOFF_MAX: Duration = Duration::from_millis(100);
/// The settings every side opens a run's publish-subscribe services with. iceoryx2 refuses to
/// open a service with settings other than its creator's, so a client in another language must
/// use these values too (the plant writes them into the run's connection file).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PubSubSettings {
    /// One writer per direction: a second controller on a run's command service is refused.
    pub max_publishers: usize,
    /// Subscribers of the state service: the controller and one observer.
    pub state_max_subscribers: usize,
    /// Subscribers of the command service: the plant.
    pub command_max_subscribers: usize,
    /// Samples a subscriber queues. Late answers of a real-time run are drained as stale.
    pub subscriber_buffer: usize,
    /// No history: a late joiner does not get old states.
    pub history_size: usize,
    /// A full subscriber queue drops its oldest sample instead of blocking the sender.
    pub safe_overflow: bool,
}

/// The settings of this project's services.
pub const PUBSUB: PubSubSettings = PubSubSettings {
    max_publishers: 1,
    state_max_subscribers: 2,
    command_max_subscribers: 1,
    subscriber_buffer: 4,
    history_size: 0,
    safe_overflow: true,
};

/// The iceoryx2 version this binary was built with (both sides of a run must use the same).
pub fn iceoryx2_version() -> String {
    iceoryx2_bb_elementary::package_version::PackageVersion::get().to_string()
}
/// How often a blocked wait looks at the termination flag.
const WAIT_SLICE_NS: u64 = 10_000_000;
/// Polls between two clock reads while polling a subscriber.
const POLLS_PER_CLOCK_READ: u32 = 16;

/// Silences iceoryx2's warnings (e.g. "no config file"), keeping errors.
pub fn quiet_iceoryx2_logs() {
    set_log_level(LogLevel::Error);
}

/// Removes the resources of dead nodes (processes killed mid-run) before this run starts.
/// Returns how many dead nodes were cleaned and how many could not be.
pub fn cleanup_stale_resources() -> Result<(u64, u64), TransportError> {
    let mut cleaned = 0;
    let mut failed = 0;
    Node::<ipc::Service>::list(user_config()?, |state| {
        if let NodeState::<ipc::Service>::Dead(view) = state {
            // iceoryx2 cleans a node without details with its global config, which would read
            // the config files: leave such a node alone.
            if view.details().is_none() {
                failed += 1;
                return CallbackProgression::Continue;
            }
            match view.try_remove_stale_resources() {
                Ok(()) => cleaned += 1,
                Err(_) => failed += 1,
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| {
        TransportError::Node(format!("listing nodes for stale-resource cleanup: {e:?}"))
    })?;
    Ok((cleaned, failed))
}

/// Outcome of waiting for a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wait {
    /// A sample may be there.
    Ready,
    /// The deadline passed.
    Timeout,
    /// SIGINT or SIGTERM arrived.
    Interrupted,
}

/// Which side of the link this process is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// Publishes states, receives commands.
    Plant,
    /// Publishes commands, receives states.
    Controller,
}

impl Side {
    fn as_str(self) -> &'static str {
        match self {
            Self::Plant => "plant",
            Self::Controller => "controller",
        }
    }
}

/// One side's ports: publish `Tx`, receive `Rx`, notify after a send, block on the peer's
/// notifications when the strategy is [`WaitStrategy::Event`].
pub struct Duplex<Tx: Debug + ZeroCopySend + 'static, Rx: Debug + ZeroCopySend + 'static> {
    tx_service: publish_subscribe::PortFactory<ipc::Service, Tx, ()>,
    rx_service: publish_subscribe::PortFactory<ipc::Service, Rx, ()>,
    tx_event: event::PortFactory<ipc::Service>,
    publisher: Publisher<ipc::Service, Tx, ()>,
    subscriber: Subscriber<ipc::Service, Rx, ()>,
    notifier: Notifier<ipc::Service>,
    listener: Option<Listener<ipc::Service>>,
    notify_peer: bool,
    wait: WaitStrategy,
    // Last field: dropped after every port.
    node: Node<ipc::Service>,
}

/// The plant's end: publishes [`PlantState`], receives [`ControlCommand`].
pub type PlantLink = Duplex<PlantState, ControlCommand>;
/// The controller's end: publishes [`ControlCommand`], receives [`PlantState`].
pub type ControllerLink = Duplex<ControlCommand, PlantState>;

fn retry<T, E: Debug>(
    what: &str,
    mut f: impl FnMut() -> Result<T, E>,
) -> Result<T, TransportError> {
    let mut backoff = OPEN_BACKOFF_FIRST;
    let mut last = String::new();
    for attempt in 1..=OPEN_ATTEMPTS {
        match f() {
            Ok(v) => return Ok(v),
            Err(e) => {
                last = format!("{e:?}");
                if attempt < OPEN_ATTEMPTS {
                    std::thread::sleep(backoff);
                    backoff = (backoff * 2).min(OPEN_BACKOFF_MAX);
                }
            }
        }
    }
    Err(TransportError::Open {
        what: what.to_string(),
        attempts: OPEN_ATTEMPTS,
        detail: last,
    })
}

fn service_name(s: &str) -> Result<ServiceName, TransportError> {
    ServiceName::new(s).map_err(|e| TransportError::Name(format!("service name '{s}': {e:?}")))
}

fn open_pubsub<T: Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    name: &str,
    max_subscribers: usize,
) -> Result<publish_subscribe::PortFactory<ipc::Service, T, ()>, TransportError> {
    let sn = service_name(name)?;
    retry(&format!("publish-subscribe service '{name}'"), || {
        node.service_builder(&sn)
            .publish_subscribe::<T>()
            .max_publishers(PUBSUB.max_publishers)
            .max_subscribers(max_subscribers)
            .subscriber_max_buffer_size(PUBSUB.subscriber_buffer)
            .history_size(PUBSUB.history_size)
            .enable_safe_overflow(PUBSUB.safe_overflow)
            .open_or_create()
    })
}

fn open_event(
    node: &Node<ipc::Service>,
    name: &str,
) -> Result<event::PortFactory<ipc::Service>, TransportError> {
    let sn = service_name(name)?;
    retry(&format!("event service '{name}'"), || {
        node.service_builder(&sn).event().open_or_create()
    })
}

impl<Tx: Debug + ZeroCopySend + Copy + 'static, Rx: Debug + ZeroCopySend + Copy + 'static>
    Duplex<Tx, Rx>
{
    fn open_named(
        side: Side,
        run_id: &str,
        tx: (&str, &str),
        rx: (&str, &str),
        wait: WaitStrategy,
    ) -> Result<Self, TransportError> {
        let node_name = NodeName::new(&format!("hil-{}-{run_id}", side.as_str()))
            .map_err(|e| TransportError::Name(format!("node name for run '{run_id}': {e:?}")))?;
        let config = user_config()?;
        let node = retry("node", || {
            NodeBuilder::new()
                .name(&node_name)
                // This user's root and shared-memory prefix; no config file is read.
                .config(config)
                // The binaries handle SIGINT/SIGTERM themselves (crate::signal).
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<ipc::Service>()
        })?;
        // The node has opened or created the user's global management segment, 0666 in
        // iceoryx2 0.10: close it to group and others.
        crate::userconf::close_global_mgmt_segment();
        // Subscribers and listeners first: once the peer sees this side's ports, everything it
        // sends is received.
        let tx_event = open_event(&node, tx.1)?;
        let rx_event = open_event(&node, rx.1)?;
        let listener = match wait {
            WaitStrategy::Event => Some(
                rx_event
                    .listener_builder()
                    .create()
                    .map_err(|e| TransportError::Port(format!("listener on '{}': {e:?}", rx.1)))?,
            ),
            _ => None,
        };
        let (state_subs, command_subs) =
            (PUBSUB.state_max_subscribers, PUBSUB.command_max_subscribers);
        let (tx_subs, rx_subs) = match side {
            Side::Plant => (state_subs, command_subs),
            Side::Controller => (command_subs, state_subs),
        };
        let rx_service = open_pubsub::<Rx>(&node, rx.0, rx_subs)?;
        let subscriber = rx_service
            .subscriber_builder()
            .buffer_size(PUBSUB.subscriber_buffer)
            .create()
            .map_err(|e| TransportError::Port(format!("subscriber on '{}': {e:?}", rx.0)))?;
        let tx_service = open_pubsub::<Tx>(&node, tx.0, tx_subs)?;
        let publisher = tx_service.publisher_builder().create().map_err(|e| {
            TransportError::Port(format!(
                "publisher on '{}': {e:?} (another {} of run '{run_id}' is connected?)",
                tx.0,
                side.as_str()
            ))
        })?;
        let notifier = tx_event
            .notifier_builder()
            .create()
            .map_err(|e| TransportError::Port(format!("notifier on '{}': {e:?}", tx.1)))?;
        Ok(Self {
            tx_service,
            rx_service,
            tx_event,
            publisher,
            subscriber,
            notifier,
            listener,
            notify_peer: false,
            wait,
            node,
        })
    }

    /// The iceoryx2 root path (with its trailing `/`) and shared-memory prefix this side's node
    /// was created with: what a client in another process must use to reach these services.
    pub fn root_and_prefix(&self) -> (String, String) {
        let g = &self.node.config().global;
        (g.root_path().to_string(), g.prefix.to_string())
    }

    /// The wait strategy in use.
    pub fn wait_strategy(&self) -> WaitStrategy {
        self.wait
    }

    /// Waits until the peer's subscriber and publisher exist (so that no sample is dropped),
    /// then notes whether the peer listens for notifications. Gives up after `timeout` or on a
    /// termination signal.
    pub fn wait_for_peer(&mut self, timeout: Duration) -> Result<(), TransportError> {
        let end = now_ns() + timeout.as_nanos() as u64;
        loop {
            let subs = self.tx_service.dynamic_config().number_of_subscribers();
            let pubs = self.rx_service.dynamic_config().number_of_publishers();
            if subs >= 1 && pubs >= 1 {
                self.notify_peer = self.tx_event.dynamic_config().number_of_listeners() >= 1;
                return Ok(());
            }
            if let Some(sig) = termination_signal() {
                return Err(TransportError::Interrupted(sig));
            }
            if now_ns() > end {
                return Err(TransportError::PeerTimeout {
                    waited_ms: timeout.as_millis() as u64,
                    subscribers: subs,
                    publishers: pubs,
                });
            }
            std::thread::sleep(Duration::from_micros(200));
        }
    }

    /// Publishes one sample and notifies the peer if it blocks on events. No allocation: the
    /// sample is loaned from the shared-memory segment.
    #[inline]
    pub fn send(&self, value: Tx) -> Result<(), TransportError> {
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| TransportError::Send(format!("loan: {e:?}")))?;
        sample
            .write_payload(value)
            .send()
            .map_err(|e| TransportError::Send(format!("{e:?}")))?;
        if self.notify_peer {
            self.notifier
                .notify()
                .map_err(|e| TransportError::Send(format!("notify: {e:?}")))?;
        }
        Ok(())
    }

    /// Takes the oldest queued sample, if any.
    #[inline]
    pub fn try_recv(&self) -> Result<Option<Rx>, TransportError> {
        match self.subscriber.receive() {
            Ok(Some(s)) => Ok(Some(*s.payload())),
            Ok(None) => Ok(None),
            Err(e) => Err(TransportError::Receive(format!("{e:?}"))),
        }
    }

    /// Waits, by the endpoint's strategy, until a sample is queued or `deadline_ns`
    /// (CLOCK_MONOTONIC) passes.
    #[inline]
    pub fn wait_until(&self, deadline_ns: u64) -> Result<Wait, TransportError> {
        match self.wait {
            WaitStrategy::Spin | WaitStrategy::Yield => {
                let mut polls = 0u32;
                loop {
                    if self.has_samples()? {
                        return Ok(Wait::Ready);
                    }
                    polls += 1;
                    if polls == POLLS_PER_CLOCK_READ {
                        polls = 0;
                        if now_ns() >= deadline_ns {
                            return Ok(Wait::Timeout);
                        }
                        if termination_signal().is_some() {
                            return Ok(Wait::Interrupted);
                        }
                    }
                    if self.wait == WaitStrategy::Yield {
                        std::thread::yield_now();
                    } else {
                        std::hint::spin_loop();
                    }
                }
            }
            WaitStrategy::Event => loop {
                if self.has_samples()? {
                    return Ok(Wait::Ready);
                }
                let now = now_ns();
                if now >= deadline_ns {
                    return Ok(Wait::Timeout);
                }
                if termination_signal().is_some() {
                    return Ok(Wait::Interrupted);
                }
                let slice = (deadline_ns - now).min(WAIT_SLICE_NS);
                let listener = self
                    .listener
                    .as_ref()
                    .ok_or_else(|| TransportError::Receive("event wait without listener".into()))?;
                // EINTR is not a transport fault: Linux fails epoll and futex waits with it after
                // the process was stopped (SIGSTOP, a debugger, a frozen cgroup) and continued,
                // even without a handler. The loop head re-checks samples, the deadline and a real
                // termination request, so an interrupted wait just waits again.
                match listener.timed_wait(|_| {}, Duration::from_nanos(slice)) {
                    Ok(_) | Err(ListenerWaitError::InterruptSignal) => {}
                    Err(e) => return Err(TransportError::Receive(format!("event wait: {e:?}"))),
                }
                // Drain notifications that arrived meanwhile, so that a stale one does not wake
                // the next wait for nothing.
                match listener.try_wait(|_| {}) {
                    Ok(_) | Err(ListenerWaitError::InterruptSignal) => {}
                    Err(e) => return Err(TransportError::Receive(format!("event drain: {e:?}"))),
                }
            },
        }
    }

    /// One pause of a receive loop that found nothing: a poll (spin or yield, the clock read
    /// every few polls) or a blocking event wait. Some(..) ends the receive.
    #[inline]
    fn pause(&self, polls: &mut u32, deadline_ns: u64) -> Result<Option<Wait>, TransportError> {
        match self.wait {
            WaitStrategy::Spin | WaitStrategy::Yield => {
                *polls += 1;
                if *polls >= POLLS_PER_CLOCK_READ {
                    *polls = 0;
                    if now_ns() >= deadline_ns {
                        return Ok(Some(Wait::Timeout));
                    }
                    if termination_signal().is_some() {
                        return Ok(Some(Wait::Interrupted));
                    }
                }
                if self.wait == WaitStrategy::Yield {
                    std::thread::yield_now();
                } else {
                    std::hint::spin_loop();
                }
                Ok(None)
            }
            WaitStrategy::Event => match self.wait_until(deadline_ns)? {
                Wait::Ready => Ok(None),
                w => Ok(Some(w)),
            },
        }
    }

    #[inline]
    fn has_samples(&self) -> Result<bool, TransportError> {
        self.subscriber
            .has_samples()
            .map_err(|e| TransportError::Receive(format!("{e:?}")))
    }

    /// True once the peer's publisher is gone: it dropped it (a finished run) or its process
    /// died and this call's dead-node cleanup removed it. Not for the hot path.
    pub fn peer_gone(&self) -> bool {
        let _ = self.node.try_cleanup_dead_nodes();
        self.rx_service.dynamic_config().number_of_publishers() == 0
    }

    /// Number of subscribers on this side's publish service (1 when the peer is connected).
    pub fn peer_subscribers(&self) -> usize {
        self.tx_service.dynamic_config().number_of_subscribers()
    }
}

impl PlantLink {
    /// Opens the plant's end of run `run_id`.
    pub fn open_plant(run_id: &str, wait: WaitStrategy) -> Result<Self, TransportError> {
        let n = ServiceNames::for_run(run_id).map_err(TransportError::Name)?;
        Self::open_named(
            Side::Plant,
            run_id,
            (&n.state, &n.state_event),
            (&n.command, &n.command_event),
            wait,
        )
    }

    /// Waits until the command answering `step` arrives, or `deadline_ns` passes. Commands for
    /// earlier steps (late answers) are dropped and counted in `stale`; any other sample is
    /// returned for the caller to validate (a wrong step or tag is rejected there).
    #[inline]
    pub fn receive_command(
        &self,
        step: u64,
        deadline_ns: u64,
        stale: &mut u64,
    ) -> Result<Received<ControlCommand>, TransportError> {
        let mut polls = 0u32;
        loop {
            while let Some(cmd) = self.try_recv()? {
                if cmd.header.step < step {
                    *stale += 1;
                    continue;
                }
                return Ok(Received::Sample(cmd));
            }
            match self.pause(&mut polls, deadline_ns)? {
                None => {}
                Some(Wait::Timeout) => {
                    // One last look: a command that arrived while this process could not look
                    // (descheduled or stopped past the deadline) is not late.
                    while let Some(cmd) = self.try_recv()? {
                        if cmd.header.step < step {
                            *stale += 1;
                            continue;
                        }
                        return Ok(Received::Sample(cmd));
                    }
                    return Ok(Received::Timeout);
                }
                Some(_) => return Ok(Received::Interrupted),
            }
        }
    }
}

impl ControllerLink {
    /// Opens the controller's end of run `run_id`.
    pub fn open_controller(run_id: &str, wait: WaitStrategy) -> Result<Self, TransportError> {
        let n = ServiceNames::for_run(run_id).map_err(TransportError::Name)?;
        Self::open_named(
            Side::Controller,
            run_id,
            (&n.command, &n.command_event),
            (&n.state, &n.state_event),
            wait,
        )
    }

    /// Waits for the newest state with a step after `after` (None: any), draining older ones
    /// (counted in `skipped`), until `deadline_ns`.
    #[inline]
    pub fn receive_state(
        &self,
        after: Option<u64>,
        deadline_ns: u64,
        skipped: &mut u64,
    ) -> Result<Received<PlantState>, TransportError> {
        let mut polls = 0u32;
        loop {
            let mut newest: Option<PlantState> = None;
            while let Some(s) = self.try_recv()? {
                let fresh = after.is_none_or(|a| s.header.step > a);
                if !fresh {
                    *skipped += 1;
                    continue;
                }
                if newest.is_some() {
                    *skipped += 1;
                }
                newest = Some(s);
            }
            if let Some(s) = newest {
                return Ok(Received::Sample(s));
            }
            match self.pause(&mut polls, deadline_ns)? {
                None => {}
                Some(Wait::Timeout) => return Ok(Received::Timeout),
                Some(_) => return Ok(Received::Interrupted),
            }
        }
    }
}

/// Outcome of a receive with a deadline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Received<T> {
    /// A sample for the caller to validate.
    Sample(T),
    /// Nothing by the deadline.
    Timeout,
    /// SIGINT or SIGTERM arrived while waiting.
    Interrupted,
}
