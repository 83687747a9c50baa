//! Latency histograms: recording in nanoseconds, the percentile summary every part reports, and
//! the HdrHistogram V2 interval log (`.hlog`) that tools such as HistogramLogProcessor read.
//!
//! Values are recorded in nanoseconds with 3 significant digits (relative error at most 0.1 %)
//! over 1 ns to 60 s; figures are reported in microseconds.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;
use std::time::{Duration, SystemTime};

use anyhow::{Context, Result};
use hdrhistogram::serialization::interval_log::{IntervalLogWriterBuilder, Tag};
use hdrhistogram::serialization::V2DeflateSerializer;
use hdrhistogram::Histogram;
use serde::ser::{SerializeMap, Serializer};
use serde::Serialize;

/// Highest value a histogram holds, ns (60 s); larger samples are clamped to it.
pub const MAX_NS: u64 = 60_000_000_000;

/// A new nanosecond histogram, allocated once before a measurement loop.
pub fn new_ns() -> Histogram<u64> {
    // Invariant: the bounds (1, 60e9, 3 digits) are valid constants, so creation cannot fail.
    Histogram::new_with_bounds(1, MAX_NS, 3).expect("constant histogram bounds are valid")
}

/// Records `ns`, clamped to 1 ns .. [`MAX_NS`]. Never allocates and never fails.
#[inline]
pub fn record(h: &mut Histogram<u64>, ns: u64) {
    h.saturating_record(ns.clamp(1, MAX_NS));
}

/// The percentile summary of one histogram, in microseconds.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Percentiles {
    /// Number of samples.
    pub count: u64,
    /// Median, us.
    pub p50_us: f64,
    /// 99th percentile, us.
    pub p99_us: f64,
    /// 99.9th percentile, us.
    pub p99_9_us: f64,
    /// 99.99th percentile, us.
    pub p99_99_us: f64,
    /// Largest sample, us.
    pub max_us: f64,
    /// Mean, us.
    pub mean_us: f64,
}

impl Percentiles {
    /// Summarises `h`; an empty histogram gives zero count and zero figures.
    pub fn of(h: &Histogram<u64>) -> Self {
        let us = |ns: u64| ns as f64 / 1_000.0;
        if h.is_empty() {
            return Self {
                count: 0,
                p50_us: 0.0,
                p99_us: 0.0,
                p99_9_us: 0.0,
                p99_99_us: 0.0,
                max_us: 0.0,
                mean_us: 0.0,
            };
        }
        Self {
            count: h.len(),
            p50_us: us(h.value_at_quantile(0.5)),
            p99_us: us(h.value_at_quantile(0.99)),
            p99_9_us: us(h.value_at_quantile(0.999)),
            p99_99_us: us(h.value_at_quantile(0.9999)),
            max_us: us(h.max()),
            mean_us: h.mean() / 1_000.0,
        }
    }
}

/// Percentiles written flat into the enclosing JSON object, for scripts that read one number:
/// `<prefix>_p50_us`, `<prefix>_p99_us`, `<prefix>_p99_9_us`, `<prefix>_p99_99_us` and
/// `<prefix>_max_us` (no count, no mean). Use it with `#[serde(flatten)]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Flat {
    /// Key prefix.
    pub prefix: &'static str,
    /// The figures, us.
    pub pct: Percentiles,
}

impl Flat {
    fn entries<M: SerializeMap>(&self, m: &mut M) -> Result<(), M::Error> {
        let p = &self.pct;
        for (suffix, v) in [
            ("p50_us", p.p50_us),
            ("p99_us", p.p99_us),
            ("p99_9_us", p.p99_9_us),
            ("p99_99_us", p.p99_99_us),
            ("max_us", p.max_us),
        ] {
            m.serialize_entry(&format!("{}_{suffix}", self.prefix), &v)?;
        }
        Ok(())
    }
}

impl Serialize for Flat {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(Some(5))?;
        self.entries(&mut m)?;
        m.end()
    }
}

/// One histogram's percentiles reported twice in the enclosing JSON object: nested under
/// `<key>` (every field of [`Percentiles`]) and flat as `<key>_p50_us` .. `<key>_max_us`
/// (see [`Flat`]). Use it with `#[serde(flatten)]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Figure {
    /// Key of the nested object and prefix of the flat keys.
    pub key: &'static str,
    /// The figures, us.
    pub pct: Percentiles,
}

impl Figure {
    /// The percentiles of `h` under `key`.
    pub fn of(key: &'static str, h: &Histogram<u64>) -> Self {
        Self {
            key,
            pct: Percentiles::of(h),
        }
    }
}

impl Serialize for Figure {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(Some(6))?;
        m.serialize_entry(self.key, &self.pct)?;
        Flat {
            prefix: self.key,
            pct: self.pct,
        }
        .entries(&mut m)?;
        m.end()
    }
}

/// A histogram kept for the interval logs and the percentile plot.
pub struct Kept {
    /// Report key of the part (names its `<part>.hlog`).
    pub part: &'static str,
    /// Tag of the histogram in the log.
    pub tag: &'static str,
    /// Curve label in the plot.
    pub label: String,
    /// Values, ns.
    pub hist: Histogram<u64>,
    /// Start of the measurement since the bench started.
    pub start: Duration,
    /// Length of the measurement.
    pub duration: Duration,
    /// Whether the plot shows it.
    pub plot: bool,
}

/// One histogram to be written into an interval log.
pub struct Tagged<'a> {
    /// Tag of the interval line (no spaces, commas or colons).
    pub tag: &'a str,
    /// The histogram, values in ns.
    pub hist: &'a Histogram<u64>,
    /// Offset of the measurement's start from the log's start time.
    pub start: Duration,
    /// How long the measurement took.
    pub duration: Duration,
}

/// Writes `hists` as one HdrHistogram V2 interval log (compressed V2 encoding, base64 per line)
/// at `path`, with `comment` in the header. The log's max-value column is in microseconds.
pub fn write_hlog(path: &Path, comment: &str, started: SystemTime, hists: &[Tagged]) -> Result<()> {
    let file = File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut out = BufWriter::new(file);
    let mut serializer = V2DeflateSerializer::new();
    {
        let mut writer = IntervalLogWriterBuilder::new()
            .add_comment(comment)
            .add_comment("values in nanoseconds")
            .with_start_time(started)
            .with_base_time(started)
            .with_max_value_divisor(1_000.0)
            .begin_log_with(&mut out, &mut serializer)
            .with_context(|| format!("writing the header of {}", path.display()))?;
        for t in hists {
            let tag = Tag::new(t.tag)
                .with_context(|| format!("histogram tag '{}' is not a valid log tag", t.tag))?;
            writer
                .write_histogram(t.hist, t.start, t.duration, Some(tag))
                .map_err(|e| anyhow::anyhow!("{e}"))
                .with_context(|| format!("writing histogram '{}' to {}", t.tag, path.display()))?;
        }
    }
    out.flush()
        .with_context(|| format!("flushing {}", path.display()))?;
    Ok(())
}

/// Reads every tagged histogram of an HdrHistogram interval log (V2 or V2 deflate encoding),
/// in file order. Untagged intervals get the tag "".
pub fn read_hlog(path: &Path) -> Result<Vec<(String, Histogram<u64>)>> {
    use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};
    use hdrhistogram::serialization::Deserializer;
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let mut out = Vec::new();
    let mut de = Deserializer::new();
    for (i, entry) in IntervalLogIterator::new(&bytes).enumerate() {
        let entry = entry
            .map_err(|e| anyhow::anyhow!("{e:?}"))
            .with_context(|| {
                format!(
                    "{}: entry {} is not a valid interval log line",
                    path.display(),
                    i + 1
                )
            })?;
        if let LogEntry::Interval(ih) = entry {
            let tag = ih.tag().map(|t| t.as_str().to_string()).unwrap_or_default();
            let raw = base64_decode(ih.encoded_histogram()).with_context(|| {
                format!("{}: histogram '{tag}' is not valid base64", path.display())
            })?;
            let h: Histogram<u64> = de
                .deserialize(&mut raw.as_slice())
                .map_err(|e| anyhow::anyhow!("{e:?}"))
                .with_context(|| {
                    format!("{}: histogram '{tag}' does not decode", path.display())
                })?;
            out.push((tag, h));
        }
    }
    Ok(out)
}

/// Standard base64 (RFC 4648, with or without padding).
fn base64_decode(s: &str) -> Result<Vec<u8>> {
    const T: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = Vec::with_capacity(s.len() * 3 / 4);
    let mut acc = 0u32;
    let mut bits = 0;
    for c in s.bytes().filter(|c| *c != b'=') {
        let v = T
            .iter()
            .position(|t| *t == c)
            .ok_or_else(|| anyhow::anyhow!("byte {c:#04x} is not base64"))? as u32;
        acc = (acc << 6) | v;
        bits += 6;
        if bits >= 8 {
            bits -= 8;
            out.push((acc >> bits) as u8);
            acc &= (1 << bits) - 1;
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_are_reported_in_microseconds() {
        let mut h = new_ns();
        for v in 1..=1000u64 {
            record(&mut h, v * 1_000);
        }
        let p = Percentiles::of(&h);
        assert_eq!(p.count, 1000);
        assert!((p.p50_us - 500.0).abs() < 1.0, "{p:?}");
        assert!((p.max_us - 1000.0).abs() < 1.0, "{p:?}");
    }

    #[test]
    fn out_of_range_samples_are_clamped_not_lost() {
        let mut h = new_ns();
        record(&mut h, 0);
        record(&mut h, u64::MAX);
        assert_eq!(h.len(), 2);
    }

    #[test]
    fn interval_log_reads_back_with_its_tags_and_counts() {
        let dir = std::env::temp_dir().join(format!("hil-hlog-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.hlog");
        let mut a = new_ns();
        let mut b = new_ns();
        record(&mut a, 1_500);
        record(&mut b, 2_500);
        record(&mut b, 3_500);
        let now = SystemTime::now();
        let d = Duration::from_secs(1);
        write_hlog(
            &path,
            "test",
            now,
            &[
                Tagged {
                    tag: "a",
                    hist: &a,
                    start: Duration::ZERO,
                    duration: d,
                },
                Tagged {
                    tag: "b",
                    hist: &b,
                    start: d,
                    duration: d,
                },
            ],
        )
        .unwrap();
        let seen: Vec<(String, u64)> = read_hlog(&path)
            .unwrap()
            .into_iter()
            .map(|(t, h)| (t, h.len()))
            .collect();
        assert_eq!(seen, vec![("a".into(), 1), ("b".into(), 2)]);
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn figure_writes_nested_and_flat_keys_and_flat_only_the_flat_ones() {
        #[derive(Serialize)]
        struct Part {
            #[serde(flatten)]
            rtt: Figure,
            #[serde(flatten)]
            late: Flat,
            #[serde(flatten)]
            absent: Option<Figure>,
        }
        let mut h = new_ns();
        record(&mut h, 2_000);
        let rtt = Figure::of("rtt", &h);
        let late = Flat {
            prefix: "timer_late",
            pct: rtt.pct,
        };
        let v = serde_json::to_value(Part {
            rtt,
            late,
            absent: None,
        })
        .unwrap();
        let keys: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
        let mut want = vec!["rtt".to_string()];
        for prefix in ["rtt", "timer_late"] {
            for q in ["p50_us", "p99_us", "p99_9_us", "p99_99_us", "max_us"] {
                want.push(format!("{prefix}_{q}"));
            }
        }
        want.sort_unstable();
        assert_eq!(keys, want);
        assert_eq!(v["rtt"]["count"], 1);
        assert_eq!(v["rtt"], serde_json::to_value(rtt.pct).unwrap());
        assert_eq!(v["rtt_p50_us"], v["rtt"]["p50_us"]);
        assert_eq!(v["timer_late_max_us"], v["rtt"]["max_us"]);
    }
}
