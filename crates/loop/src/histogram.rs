//! Latency histograms in ns that can be recorded from the hot path.
//!
//! [`LatencyHistogram`] wraps an HdrHistogram covering 1 ns .. 60 s at 3 significant digits
//! (values are exact to 0.1 %). All of its memory is allocated, and touched, in
//! [`LatencyHistogram::new`]; [`LatencyHistogram::record`] then only increments a counter: it never
//! allocates, locks or fails, and a value above 60 s is clamped to 60 s (a loop stalled that long
//! has bigger problems than a clamped sample).
//!
//! ```
//! use hil_loop::histogram::LatencyHistogram;
//!
//! let mut h = LatencyHistogram::new();
//! for ns in [1_000, 2_000, 3_000, 100_000] {
//!     h.record(ns);
//! }
//! let s = h.summary();
//! assert_eq!(s.count, 4);
//! assert_eq!(s.p50, 2_000);
//! assert!(s.max >= 100_000 && s.max < 100_100); // 3 significant digits
//! assert_eq!(LatencyHistogram::new().summary().max, 0); // empty: all zeros
//! ```

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

/// The highest value a [`LatencyHistogram`] tracks: 60 s in ns. Larger values are clamped.
pub const MAX_TRACKABLE_NS: u64 = 60 * 1_000_000_000;

/// Significant decimal digits kept by a [`LatencyHistogram`] (a relative error of at most 0.1 %).
pub const SIGNIFICANT_DIGITS: u8 = 3;

/// A histogram of latencies in ns, 1 ns .. 60 s, allocated up front.
#[derive(Debug, Clone)]
pub struct LatencyHistogram {
    inner: Histogram<u64>,
}

/// Percentiles of a [`LatencyHistogram`], in ns (`mean` too). All zeros when nothing was recorded.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct LatencySummary {
    /// Number of recorded values.
    pub count: u64,
    /// Mean, in ns.
    pub mean: f64,
    /// Median, in ns.
    pub p50: u64,
    /// 90th percentile, in ns.
    pub p90: u64,
    /// 99th percentile, in ns.
    pub p99: u64,
    /// 99.9th percentile, in ns.
    pub p999: u64,
    /// 99.99th percentile, in ns.
    pub p9999: u64,
    /// Largest recorded value, in ns (to the histogram's resolution).
    pub max: u64,
}

impl LatencySummary {
    /// The summary of any nanosecond histogram (for example one read back from a process).
    pub fn of(h: &Histogram<u64>) -> Self {
        if h.is_empty() {
            // HdrHistogram's max/mean of an empty histogram are not meaningful: report zeros.
            return Self::default();
        }
        Self {
            count: h.len(),
            mean: h.mean(),
            p50: h.value_at_quantile(0.50),
            p90: h.value_at_quantile(0.90),
            p99: h.value_at_quantile(0.99),
            p999: h.value_at_quantile(0.999),
            p9999: h.value_at_quantile(0.9999),
            max: h.max(),
        }
    }
}

impl LatencyHistogram {
    /// An empty histogram for 1 ns .. 60 s at 3 significant digits (about 220 KB).
    pub fn new() -> Self {
        // The bounds are constants that HdrHistogram accepts (low >= 1, high >= 2 * low, sigfig
        // <= 5), so creation cannot fail; only the allocation could, and that aborts anyway.
        let mut inner = Histogram::<u64>::new_with_bounds(1, MAX_TRACKABLE_NS, SIGNIFICANT_DIGITS)
            .expect("constant, valid histogram bounds");
        // The counts are allocated zeroed, i.e. as untouched pages the kernel maps on first write.
        // Writing them all now moves those page faults out of `record` (the hot path).
        inner.reset();
        Self { inner }
    }

    /// Records one value in ns; a value above 60 s is recorded as 60 s. Never allocates or fails.
    #[inline]
    pub fn record(&mut self, ns: u64) {
        self.inner.saturating_record(ns);
    }

    /// Number of recorded values.
    pub fn count(&self) -> u64 {
        self.inner.len()
    }

    /// Whether nothing was recorded.
    pub fn is_empty(&self) -> bool {
        self.inner.is_empty()
    }

    /// Count, mean, percentiles and max, in ns; all zeros for an empty histogram.
    pub fn summary(&self) -> LatencySummary {
        LatencySummary::of(&self.inner)
    }

    /// Forgets every recorded value (keeps the memory).
    pub fn reset(&mut self) {
        self.inner.reset();
    }

    /// Adds every value recorded in `other` to `self`.
    pub fn add(&mut self, other: &LatencyHistogram) {
        // Both histograms have the same bounds, so HdrHistogram's fast path cannot fail. Should
        // someone build `other` differently via `inner`, fall back to re-recording its values
        // (clamped), which cannot fail either.
        if self.inner.add(&other.inner).is_err() {
            for v in other.inner.iter_recorded() {
                self.inner
                    .saturating_record_n(v.value_iterated_to(), v.count_at_value());
            }
        }
    }

    /// The underlying HdrHistogram, e.g. to write a `.hgrm` percentile distribution.
    pub fn inner(&self) -> &Histogram<u64> {
        &self.inner
    }

    /// The histogram in HdrHistogram's V2 serial form, base64-encoded: how a process hands its
    /// whole distribution to a benchmark. Not for the hot path (it allocates).
    pub fn to_base64(&self) -> String {
        use base64::Engine as _;
        use hdrhistogram::serialization::{Serializer as _, V2Serializer};
        let mut bytes = Vec::new();
        // Serializing into a Vec cannot fail for a histogram built by `new`.
        if V2Serializer::new()
            .serialize(&self.inner, &mut bytes)
            .is_err()
        {
            bytes.clear();
        }
        base64::engine::general_purpose::STANDARD.encode(bytes)
    }

    /// Reads back [`LatencyHistogram::to_base64`]; `None` if the text is not one.
    pub fn from_base64(text: &str) -> Option<Histogram<u64>> {
        use base64::Engine as _;
        let bytes = base64::engine::general_purpose::STANDARD
            .decode(text)
            .ok()?;
        hdrhistogram::serialization::Deserializer::new()
            .deserialize(&mut bytes.as_slice())
            .ok()
    }
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod serial_tests {
    use super::*;

    #[test]
    fn a_histogram_survives_its_base64_form() {
        let mut h = LatencyHistogram::new();
        for v in [120u64, 950, 1_000, 5_000_000] {
            h.record(v);
        }
        let back = LatencyHistogram::from_base64(&h.to_base64()).unwrap();
        assert_eq!(back.len(), 4);
        assert_eq!(back.max(), h.inner().max());
        assert!(LatencyHistogram::from_base64("not base64!").is_none());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_empty_histogram_summarises_to_zeros() {
        let h = LatencyHistogram::new();
        assert_eq!(h.count(), 0);
        assert_eq!(h.summary(), LatencySummary::default());
        let s = h.summary();
        assert_eq!((s.count, s.p50, s.p9999, s.max), (0, 0, 0, 0));
        assert_eq!(s.mean, 0.0);
    }

    #[test]
    fn percentiles_follow_the_recorded_values() {
        let mut h = LatencyHistogram::new();
        for ns in 1..=1000 {
            h.record(ns);
        }
        let s = h.summary();
        assert_eq!(s.count, 1000);
        assert_eq!(s.p50, 500);
        assert_eq!(s.p90, 900);
        assert_eq!(s.p99, 990);
        assert_eq!(s.p999, 999);
        assert_eq!(s.p9999, 1000);
        assert_eq!(s.max, 1000);
        assert!((s.mean - 500.5).abs() < 1e-9);
    }

    #[test]
    fn out_of_range_values_are_clamped_not_lost() {
        let mut h = LatencyHistogram::new();
        h.record(0);
        h.record(u64::MAX);
        assert_eq!(h.count(), 2);
        let s = h.summary();
        // The clamped value lands in the top bucket: 60 s to 3 significant digits.
        assert!(s.max >= MAX_TRACKABLE_NS);
        assert!(s.max < MAX_TRACKABLE_NS + MAX_TRACKABLE_NS / 1000);
    }

    #[test]
    fn adding_merges_counts_and_reset_empties() {
        let mut a = LatencyHistogram::new();
        let mut b = LatencyHistogram::new();
        a.record(10);
        b.record(20);
        b.record(30);
        a.add(&b);
        assert_eq!(a.count(), 3);
        assert_eq!(a.summary().max, 30);
        assert_eq!(b.count(), 2);
        a.reset();
        assert!(a.is_empty());
        assert_eq!(a.summary(), LatencySummary::default());
        // The memory is kept: recording after a reset works as before.
        a.record(5);
        assert_eq!(a.summary().p50, 5);
    }

    #[test]
    fn summary_serialises_with_the_agreed_field_names() {
        let mut h = LatencyHistogram::new();
        h.record(1_000);
        let json = serde_json::to_value(h.summary()).expect("summary serialises");
        let mut keys: Vec<&str> = json
            .as_object()
            .expect("an object")
            .keys()
            .map(String::as_str)
            .collect();
        keys.sort_unstable();
        assert_eq!(
            keys,
            ["count", "max", "mean", "p50", "p90", "p99", "p999", "p9999"]
        );
        let back: LatencySummary = serde_json::from_value(json).expect("summary deserialises");
        assert_eq!(back, h.summary());
    }
}
