//! How a process waits for its peer's sample.
//!
//! Measured on a 2-vCPU VM (reference ICEORYX2.md): busy polling on distinct pinned cores gives
//! the shortest round trip (about 1.4 us) but two pollers on one core stall for milliseconds;
//! a `sched_yield` hand-off on a shared core costs about 2 us with the better tail; a blocking
//! event wait costs 8 to 50 us but leaves the core idle, which is what a real-time run wants
//! between its 1 ms ticks.

use std::fmt;

/// The wait strategy of one endpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WaitStrategy {
    /// Busy poll. Only on distinct pinned cores, never under SCHED_FIFO.
    Spin,
    /// Poll, and `sched_yield` between polls so that a peer on the same core runs.
    Yield,
    /// Block on the paired iceoryx2 event service; the peer notifies after each send.
    Event,
}

impl WaitStrategy {
    /// Parses the command-line name: spin, yield or event (`auto` is resolved by [`choose`]).
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "spin" => Some(Self::Spin),
            "yield" => Some(Self::Yield),
            "event" => Some(Self::Event),
            _ => None,
        }
    }

    /// Command-line name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Spin => "spin",
            Self::Yield => "yield",
            Self::Event => "event",
        }
    }

    /// The strategy to use once the thread runs under SCHED_FIFO: polling would starve a peer
    /// sharing the core and gets throttled by the kernel, so both polling kinds become events.
    pub fn under_fifo(self) -> Self {
        Self::Event
    }
}

impl fmt::Display for WaitStrategy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A wait strategy as a user chooses it: one of the three, or `auto` ([`choose`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum WaitChoice {
    /// Event waits in real time, spin when pinned to distinct cores, otherwise yield.
    #[default]
    Auto,
    /// Busy poll.
    Spin,
    /// Poll with `sched_yield` between polls.
    Yield,
    /// Block on the paired iceoryx2 event service.
    Event,
}

impl WaitChoice {
    /// The strategy this choice means for a run paced in real time or not, with the two
    /// processes pinned to distinct cores or not.
    pub fn resolve(self, realtime: bool, pinned_distinct_cores: bool) -> WaitStrategy {
        match self {
            Self::Auto => choose(realtime, pinned_distinct_cores),
            Self::Spin => WaitStrategy::Spin,
            Self::Yield => WaitStrategy::Yield,
            Self::Event => WaitStrategy::Event,
        }
    }

    /// Command-line name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Auto => "auto",
            Self::Spin => "spin",
            Self::Yield => "yield",
            Self::Event => "event",
        }
    }
}

impl From<WaitStrategy> for WaitChoice {
    fn from(w: WaitStrategy) -> Self {
        match w {
            WaitStrategy::Spin => Self::Spin,
            WaitStrategy::Yield => Self::Yield,
            WaitStrategy::Event => Self::Event,
        }
    }
}

/// The automatic choice: event waits when idling between real-time ticks, spin only when the two
/// processes are pinned to distinct cores, otherwise the yield hand-off.
pub fn choose(realtime: bool, pinned_distinct_cores: bool) -> WaitStrategy {
    if realtime {
        WaitStrategy::Event
    } else if pinned_distinct_cores {
        WaitStrategy::Spin
    } else {
        WaitStrategy::Yield
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn auto_choice_never_spins_unless_on_distinct_pinned_cores() {
        assert_eq!(choose(false, false), WaitStrategy::Yield);
        assert_eq!(choose(false, true), WaitStrategy::Spin);
        assert_eq!(choose(true, true), WaitStrategy::Event);
        assert_eq!(choose(true, false), WaitStrategy::Event);
    }

    #[test]
    fn names_round_trip() {
        for w in [WaitStrategy::Spin, WaitStrategy::Yield, WaitStrategy::Event] {
            assert_eq!(WaitStrategy::parse(w.as_str()), Some(w));
        }
        assert_eq!(WaitStrategy::parse("busy"), None);
    }
}
