//! The HdrHistogram "percentile distribution" text format (`.hgrm`), as written by Java
//! HdrHistogram's `AbstractHistogram.outputPercentileDistribution` and read by the HdrHistogram
//! online plotter and `HistogramLogProcessor`-based tooling.
//!
//! Values are recorded in nanoseconds and divided by `unit_ratio` on output (1000.0 gives
//! microseconds). Like Java, values are printed with as many decimals as the histogram has
//! significant digits (3 for the usual `Histogram::new(3)`).

use std::fmt::Write as _;
use std::path::Path;

use hdrhistogram::Histogram;

/// Ticks per half distance to 100% that [`write_hgrm`] uses, the Java tools' default.
pub const DEFAULT_TICKS_PER_HALF: u32 = 5;

/// Formats the percentile distribution of `h` exactly like Java's
/// `outputPercentileDistribution(out, ticks_per_half, unit_ratio)`: a header, one line per
/// percentile tick, the last one (percentile 1.0) without the `1/(1-Percentile)` column, then
/// the mean/stddev, max/count and buckets/sub-buckets summary lines.
///
/// An empty histogram gives the header and the summary lines only. A `unit_ratio` that is not
/// a positive finite number is treated as 1.0 (raw nanoseconds) rather than printing NaNs;
/// `ticks_per_half` 0 is treated as 1.
pub fn percentile_distribution(h: &Histogram<u64>, unit_ratio: f64, ticks_per_half: u32) -> String {
    let ratio = if unit_ratio.is_finite() && unit_ratio > 0.0 {
        unit_ratio
    } else {
        1.0
    };
    // Java prints numberOfSignificantValueDigits decimals for values.
    let prec = usize::from(h.sigfig());
    let mut out = String::new();
    // `fmt::Write` for `String` cannot fail, so the results of `writeln!` are ignored.
    let _ = writeln!(
        out,
        "{:>12} {:>14} {:>10} {:>14}\n",
        "Value", "Percentile", "TotalCount", "1/(1-Percentile)"
    );

    if !h.is_empty() {
        let mut total = 0u64;
        // The crate's iterator asserts ticks > 0; clamp so odd input cannot panic.
        for v in h.iter_quantiles(ticks_per_half.max(1)) {
            total += v.count_since_last_iteration();
            let value = v.value_iterated_to() as f64 / ratio;
            let q = v.quantile_iterated_to();
            if q < 1.0 {
                let _ = writeln!(
                    out,
                    "{value:12.prec$} {q:2.12} {total:10} {:14.2}",
                    1.0 / (1.0 - q)
                );
            } else {
                let _ = writeln!(out, "{value:12.prec$} {q:2.12} {total:10}");
            }
        }
    }

    let _ = writeln!(
        out,
        "#[Mean    = {:12.prec$}, StdDeviation   = {:12.prec$}]",
        h.mean() / ratio,
        h.stdev() / ratio
    );
    let _ = writeln!(
        out,
        "#[Max     = {:12.prec$}, Total count    = {:12}]",
        h.max() as f64 / ratio,
        h.len()
    );
    let _ = writeln!(
        out,
        "#[Buckets = {:12}, SubBuckets     = {:12}]",
        h.buckets(),
        sub_bucket_count(h.sigfig())
    );
    out
}

/// Writes [`percentile_distribution`] of `h` with [`DEFAULT_TICKS_PER_HALF`] to `path`.
pub fn write_hgrm(h: &Histogram<u64>, path: &Path, unit_ratio: f64) -> std::io::Result<()> {
    std::fs::write(
        path,
        percentile_distribution(h, unit_ratio, DEFAULT_TICKS_PER_HALF),
    )
}

/// The histogram's sub-bucket count, which the crate keeps private: the smallest power of two
/// that holds `2 * 10^sigfig` single-unit-resolution values (at least 2), as Java computes it.
fn sub_bucket_count(sigfig: u8) -> u64 {
    // The crate limits sigfig to 0..=5; clamp so the shift below stays small regardless.
    let largest = 2 * 10u64.pow(u32::from(sigfig.min(5)));
    largest.next_power_of_two().max(2)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn micros_1_to_1000() -> Histogram<u64> {
        let mut h = Histogram::<u64>::new(3).unwrap();
        for us in 1..=1000u64 {
            h.record(us * 1000).unwrap();
        }
        h
    }

    /// Splits a data line into (value, percentile, total count, optional 1/(1-p)).
    fn parse(line: &str) -> (f64, f64, u64, Option<f64>) {
        let f: Vec<&str> = line.split_whitespace().collect();
        assert!(f.len() == 3 || f.len() == 4, "bad line {line:?}");
        (
            f[0].parse().unwrap(),
            f[1].parse().unwrap(),
            f[2].parse().unwrap(),
            f.get(3).map(|s| s.parse().unwrap()),
        )
    }

    #[test]
    fn known_histogram_matches_the_java_layout() {
        let text = percentile_distribution(&micros_1_to_1000(), 1000.0, 5);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(
            lines[0],
            "       Value     Percentile TotalCount 1/(1-Percentile)"
        );
        assert_eq!(lines[1], "");
        assert_eq!(
            lines[2],
            "       1.000 0.000000000000          1           1.00"
        );

        let data: Vec<_> = lines[2..]
            .iter()
            .take_while(|l| !l.starts_with('#'))
            .map(|l| parse(l))
            .collect();
        assert!(data.len() > 10);
        for w in data.windows(2) {
            assert!(w[0].0 <= w[1].0, "values not monotone: {w:?}");
            assert!(w[0].1 < w[1].1, "percentiles not monotone: {w:?}");
            assert!(w[0].2 <= w[1].2, "counts not monotone: {w:?}");
        }
        for d in &data[..data.len() - 1] {
            let inv = d.3.expect("every line but the last has 1/(1-p)");
            // The column has two decimals; the percentile twelve.
            assert!(
                (inv - 1.0 / (1.0 - d.1)).abs() <= 0.005 + 1e-9 * inv,
                "{d:?}"
            );
        }
        let last_line = lines[2 + data.len() - 1];
        assert!(last_line.contains(" 1.000000000000 "), "{last_line:?}");
        let last = data[data.len() - 1];
        assert_eq!((last.1, last.2, last.3), (1.0, 1000, None));
        assert!((1000.0..1001.0).contains(&last.0), "{last:?}");

        let summary = &lines[2 + data.len()..];
        assert_eq!(summary.len(), 3);
        assert!(
            summary[0].starts_with("#[Mean    =      500."),
            "{}",
            summary[0]
        );
        assert!(summary[0].contains(", StdDeviation   =      288."));
        assert!(
            summary[1].starts_with("#[Max     =     1000."),
            "{}",
            summary[1]
        );
        assert!(summary[1].ends_with(", Total count    =         1000]"));
        assert!(summary[2].starts_with("#[Buckets = "));
        assert!(summary[2].ends_with(", SubBuckets     =         2048]"));
    }

    #[test]
    fn empty_histogram_gives_header_and_summary() {
        let h = Histogram::<u64>::new(3).unwrap();
        let text = percentile_distribution(&h, 1000.0, 5);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 5, "{text}");
        assert_eq!(
            lines[2],
            "#[Mean    =        0.000, StdDeviation   =        0.000]"
        );
        assert_eq!(
            lines[3],
            "#[Max     =        0.000, Total count    =            0]"
        );
        assert!(lines[4].ends_with("SubBuckets     =         2048]"));
    }

    #[test]
    fn odd_arguments_do_not_panic() {
        let h = micros_1_to_1000();
        let raw = percentile_distribution(&h, f64::NAN, 0);
        assert!(raw.contains("Total count    =         1000]"));
        assert!(!raw.contains("NaN"));
    }

    #[test]
    fn sub_bucket_count_follows_java() {
        assert_eq!(sub_bucket_count(0), 2);
        assert_eq!(sub_bucket_count(1), 32);
        assert_eq!(sub_bucket_count(2), 256);
        assert_eq!(sub_bucket_count(3), 2048);
        assert_eq!(sub_bucket_count(5), 262_144);
    }

    #[test]
    fn write_hgrm_writes_the_distribution() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("lat.hgrm");
        let h = micros_1_to_1000();
        write_hgrm(&h, &path, 1000.0).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text, percentile_distribution(&h, 1000.0, 5));
    }
}
