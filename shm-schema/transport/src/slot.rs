//! The blackboard link: one latest-value entry per direction instead of a sample queue.
//!
//! Measured on this 2-vCPU host (`hil bench`, ipc_limit): a polled blackboard entry round trip
//! takes about 0.5 us p50 against 1.1-2.7 us for publish-subscribe, close to the two-core
//! cache-line floor (about 0.4 us): the writer overwrites the entry in place and the reader
//! watches one generation counter, with no sample to loan, queue, release or reclaim.
//!
//! Nothing is queued, so what the step contract needs is carried by the step numbers: in
//! lockstep each side writes only after it has read the peer's value for the step before, so
//! no value is overwritten unread; in real time a value overwritten before it was read is one
//! the reader would have dropped as stale (an older state, a late command), and the gap shows
//! in the step numbers. A value is returned once: the generation counter can make a value look
//! new twice (read between a write and its counter update), so a value whose step equals the
//! last one returned is not returned again.
//!
//! The plant creates both blackboards (one entry each, key 0, the default value) and holds the
//! state writer and the command reader; the controller opens them and holds the state reader
//! and the command writer. A blackboard has one writer and here one reader, so a second
//! controller of a run is refused.

use std::cell::{Cell, RefCell};
use std::fmt::Debug;
use std::time::Duration;

use iceoryx2::port::reader::{BlackboardValue, EntryHandle, Reader};
use iceoryx2::port::writer::{EntryHandleMut, Writer};
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::blackboard;
use shm_schema::{ControlCommand, PlantState};

use crate::clock::now_ns;
use crate::endpoint::service_name;
use crate::signal::termination_signal;
use crate::TransportError;

/// The one key of each blackboard.
const KEY: u64 = 0;
/// Pause between attempts to open a blackboard its creator has not made yet.
const OPEN_PAUSE: Duration = Duration::from_millis(2);
/// The plant makes its blackboards right after its publish-subscribe ports: this long after
/// those exist without a blackboard, the plant is on the other link.
const MISMATCH_AFTER: Duration = Duration::from_secs(2);

/// A value that carries its step (the header's).
pub trait Stepped {
    /// The step of the header.
    fn step(&self) -> u64;
}

impl Stepped for PlantState {
    #[inline]
    fn step(&self) -> u64 {
        self.header.step
    }
}

impl Stepped for ControlCommand {
    #[inline]
    fn step(&self) -> u64 {
        self.header.step
    }
}

type Board = blackboard::PortFactory<ipc::Service, u64>;

/// One side's two entries. Fields drop in order: handles, ports, services.
pub(crate) struct Slots<Tx: Copy + 'static, Rx: Copy + 'static> {
    tx: EntryHandleMut<ipc::Service, u64, Tx>,
    rx: EntryHandle<ipc::Service, u64, Rx>,
    /// The value last read (its generation counter says whether the entry moved since).
    seen: RefCell<BlackboardValue<Rx>>,
    /// Step of the value last returned (u64::MAX: none yet).
    last_step: Cell<u64>,
    _writer: Writer<ipc::Service, u64>,
    _reader: Reader<ipc::Service, u64>,
    tx_board: Board,
    rx_board: Board,
}

fn create<T: Copy + ZeroCopySend + Default + Debug + 'static>(
    node: &Node<ipc::Service>,
    name: &str,
) -> Result<Board, TransportError> {
    let sn = service_name(name)?;
    crate::endpoint::retry(&format!("blackboard '{name}'"), || {
        node.service_builder(&sn)
            .blackboard_creator::<u64>()
            .max_readers(1)
            .max_nodes(2)
            .add_with_default::<T>(KEY)
            .create()
    })
}

/// Opens the blackboard `name`, waiting up to `timeout` for its creator (the plant) to make
/// it. A plant on the publish-subscribe link never does: once `plant_up` has said for
/// [`MISMATCH_AFTER`] that the plant's other ports exist, the error says so.
fn open(
    node: &Node<ipc::Service>,
    name: &str,
    timeout: Duration,
    plant_up: &dyn Fn() -> bool,
) -> Result<Board, TransportError> {
    let sn = service_name(name)?;
    let end = now_ns() + timeout.as_nanos() as u64;
    let mut up_since = 0u64;
    let mut attempts = 0u32;
    loop {
        attempts += 1;
        match node.service_builder(&sn).blackboard_opener::<u64>().open() {
            Ok(b) => return Ok(b),
            Err(e) => {
                if let Some(sig) = termination_signal() {
                    return Err(TransportError::Interrupted(sig));
                }
                let now = now_ns();
                if up_since == 0 && plant_up() {
                    up_since = now;
                }
                if up_since != 0 && now - up_since > MISMATCH_AFTER.as_nanos() as u64 {
                    return Err(TransportError::LinkMismatch(format!(
                        "the plant is up on the publish-subscribe link but has no blackboard \
                         '{name}': start both sides with the same --link"
                    )));
                }
                if now > end {
                    return Err(TransportError::Open {
                        what: format!(
                            "blackboard '{name}' (the plant makes it only on the blackboard \
                             link: start both sides with the same --link)"
                        ),
                        attempts,
                        detail: format!("{e:?}"),
                    });
                }
                std::thread::sleep(OPEN_PAUSE);
            }
        }
    }
}

impl<
        Tx: Copy + ZeroCopySend + Default + Debug + 'static,
        Rx: Copy + ZeroCopySend + Default + Debug + Stepped + 'static,
    > Slots<Tx, Rx>
{
    /// The plant's end: creates both blackboards, `tx` (its states) and `rx` (the commands).
    pub(crate) fn create(
        node: &Node<ipc::Service>,
        tx: &str,
        rx: &str,
    ) -> Result<Self, TransportError> {
        let tx_board = create::<Tx>(node, tx)?;
        let rx_board = create::<Rx>(node, rx)?;
        Self::ports(tx_board, rx_board, tx, rx, "plant")
    }

    /// The controller's end: opens both blackboards the plant made, within `timeout`.
    pub(crate) fn open(
        node: &Node<ipc::Service>,
        tx: &str,
        rx: &str,
        timeout: Duration,
        plant_up: &dyn Fn() -> bool,
    ) -> Result<Self, TransportError> {
        let rx_board = open(node, rx, timeout, plant_up)?;
        let tx_board = open(node, tx, timeout, plant_up)?;
        Self::ports(tx_board, rx_board, tx, rx, "controller")
    }

    /// The reader first, its view of the entry taken before the writer exists: the peer
    /// writes only once it sees this side's writer, so nothing it writes is taken for old.
    fn ports(
        tx_board: Board,
        rx_board: Board,
        tx: &str,
        rx: &str,
        side: &str,
    ) -> Result<Self, TransportError> {
        let reader = rx_board.reader_builder().create().map_err(|e| {
            TransportError::Port(format!(
                "reader on '{rx}': {e:?} (another {side} of this run is connected?)"
            ))
        })?;
        let rx_entry = reader
            .entry::<Rx>(&KEY)
            .map_err(|e| TransportError::Port(format!("entry of '{rx}': {e:?}")))?;
        // Taken before the writer exists: once it does the peer may write its first value,
        // which a view taken after it would already count as seen.
        let seen = RefCell::new(rx_entry.get());
        let writer = tx_board.writer_builder().create().map_err(|e| {
            TransportError::Port(format!(
                "writer on '{tx}': {e:?} (another {side} of this run is connected?)"
            ))
        })?;
        let tx_entry = writer
            .entry::<Tx>(&KEY)
            .map_err(|e| TransportError::Port(format!("entry of '{tx}': {e:?}")))?;
        Ok(Self {
            tx: tx_entry,
            rx: rx_entry,
            seen,
            last_step: Cell::new(u64::MAX),
            _writer: writer,
            _reader: reader,
            tx_board,
            rx_board,
        })
    }

    /// Overwrites this side's entry. No allocation.
    #[inline]
    pub(crate) fn write(&self, value: Tx) {
        self.tx.update_with_copy(value);
    }

    /// True when the peer's entry moved since it was last read (possibly to the value already
    /// returned: [`Self::take`] then returns None).
    #[inline]
    pub(crate) fn moved(&self) -> bool {
        !self.rx.is_up_to_date(&self.seen.borrow())
    }

    /// The peer's value if it is new. No allocation.
    #[inline]
    pub(crate) fn take(&self) -> Option<Rx> {
        if !self.moved() {
            return None;
        }
        let v = self.rx.get();
        let value = *v;
        *self.seen.borrow_mut() = v;
        let step = value.step();
        if step == self.last_step.get() {
            return None;
        }
        self.last_step.set(step);
        Some(value)
    }

    /// True while the peer's reader and writer exist.
    pub(crate) fn peer_connected(&self) -> bool {
        self.tx_board.dynamic_config().number_of_readers() >= 1
            && self.rx_board.dynamic_config().number_of_writers() >= 1
    }

    /// True once the peer's writer is gone.
    pub(crate) fn peer_gone(&self) -> bool {
        self.rx_board.dynamic_config().number_of_writers() == 0
    }

    /// Readers of this side's entry (1 when the peer is connected).
    pub(crate) fn peer_readers(&self) -> usize {
        self.tx_board.dynamic_config().number_of_readers()
    }
}
