//! References: the paper's waypoints as quintic (minimum-jerk) segments or as steps, or a user's
//! waypoint file, with analytic velocity, acceleration and jerk; and a table of signals over
//! time ([`table`]), the inputs of a model run open loop.
//!
//! Owns: what a vehicle is asked to fly, as arithmetic of time. Imports no crate of the rig, so
//! the laws, the plant's start point and the record of a flight all read the same reference.
//!
//! ```
//! use hil_reference::Reference;
//!
//! let r = Reference::parse("paper").unwrap();
//! let mid = r.sample(5.0); // halfway along the first segment
//! assert!((mid.p[0] - 0.25).abs() < 1e-12 && (mid.p[1] - 0.5).abs() < 1e-12);
//! assert_eq!(r.sample(30.0).p, [0.0, 0.0, 1.0]); // held after the last waypoint
//! ```

use std::path::{Path, PathBuf};

use thiserror::Error;

pub mod table;

/// Longest waypoint file accepted, so that a file cannot make us allocate without bound.
pub const MAX_WAYPOINTS: usize = 1_000_000;

/// A reference at one instant: position and its derivatives, yaw and its derivatives.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RefSample {
    pub p: [f64; 3],
    pub v: [f64; 3],
    pub a: [f64; 3],
    pub j: [f64; 3],
    pub psi: f64,
    pub dpsi: f64,
    pub ddpsi: f64,
}

/// A pose to reach at time `t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Waypoint {
    pub t: f64,
    pub p: [f64; 3],
    pub psi: f64,
}

/// How consecutive waypoints are joined.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Shape {
    /// s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ from each waypoint to the next: zero velocity and acceleration at
    /// every waypoint.
    Quintic,
    /// The next waypoint's pose at once, switching at each waypoint's time.
    Step,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    name: String,
    shape: Shape,
    points: Vec<Waypoint>,
}

#[derive(Debug, Error)]
pub enum ReferenceError {
    #[error("cannot read the reference file {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Format { path: PathBuf, message: String },
    #[error("{path}, line {line}: {message}")]
    Line {
        path: PathBuf,
        line: u64,
        message: String,
    },
}

const PAPER_WAYPOINTS: [Waypoint; 3] = [
    Waypoint {
        t: 0.0,
        p: [0.0, 0.0, 0.0],
        psi: 0.0,
    },
    Waypoint {
        t: 10.0,
        p: [0.5, 1.0, 1.0],
        psi: 0.0,
    },
    Waypoint {
        t: 20.0,
        p: [0.0, 0.0, 1.0],
        psi: 0.0,
    },
];

impl Reference {
    /// The paper's waypoints (0,0,0) → (0.5,1,1) at 10 s → (0,0,1) at 20 s, quintic.
    pub fn paper() -> Self {
        Self {
            name: "paper".into(),
            shape: Shape::Quintic,
            points: PAPER_WAYPOINTS.to_vec(),
        }
    }

    /// The paper's waypoints as steps: (0.5,1,1) for t < 10 s, (0,0,1) after.
    pub fn paper_step() -> Self {
        Self {
            name: "paper-step".into(),
            shape: Shape::Step,
            points: PAPER_WAYPOINTS.to_vec(),
        }
    }

    /// `paper`, `paper-step`, or the path of a waypoint CSV file (`t,x,y,z,psi`, quintic).
    pub fn parse(spec: &str) -> Result<Self, ReferenceError> {
        match spec {
            "paper" => Ok(Self::paper()),
            "paper-step" => Ok(Self::paper_step()),
            path => Self::from_csv_file(Path::new(path)),
        }
    }

    /// Waypoints joined by quintic segments, from a CSV file with the header `t,x,y,z,psi`.
    /// Times must be finite, ≥ 0 and strictly increasing.
    pub fn from_csv_file(path: &Path) -> Result<Self, ReferenceError> {
        let file = std::fs::File::open(path).map_err(|source| ReferenceError::Io {
            path: path.to_owned(),
            source,
        })?;
        let points = read_waypoints(file, path)?;
        Ok(Self {
            name: path.display().to_string(),
            shape: Shape::Quintic,
            points,
        })
    }

    /// Waypoints given in code.
    pub fn from_waypoints(
        name: &str,
        shape: Shape,
        points: Vec<Waypoint>,
    ) -> Result<Self, ReferenceError> {
        let path = PathBuf::from(name);
        if points.is_empty() {
            return Err(ReferenceError::Format {
                path,
                message: "no waypoints".into(),
            });
        }
        for (i, w) in points.iter().enumerate() {
            check_waypoint(w, i.checked_sub(1).map(|p| points[p].t)).map_err(|message| {
                ReferenceError::Line {
                    path: path.clone(),
                    line: i as u64 + 1,
                    message,
                }
            })?;
        }
        Ok(Self {
            name: name.to_owned(),
            shape,
            points,
        })
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn waypoints(&self) -> &[Waypoint] {
        &self.points
    }

    /// The first waypoint: where the vehicle starts, at rest.
    pub fn start(&self) -> Waypoint {
        self.points[0]
    }

    /// The reference at time `t`. Allocation-free; O(log n) in the number of waypoints.
    #[inline]
    pub fn sample(&self, t: f64) -> RefSample {
        let pts = &self.points;
        // Index of the first waypoint strictly after t.
        let next = pts.partition_point(|w| w.t <= t);
        match self.shape {
            Shape::Step => {
                let w = pts[next.min(pts.len() - 1)];
                hold(&w)
            }
            Shape::Quintic => {
                if next == 0 {
                    hold(&pts[0])
                } else if next == pts.len() {
                    hold(&pts[pts.len() - 1])
                } else {
                    quintic(&pts[next - 1], &pts[next], t)
                }
            }
        }
    }
}

fn hold(w: &Waypoint) -> RefSample {
    RefSample {
        p: w.p,
        psi: w.psi,
        ..RefSample::default()
    }
}

/// The minimum-jerk segment from `w0` to `w1`, at time `t` in [w0.t, w1.t).
#[inline]
fn quintic(w0: &Waypoint, w1: &Waypoint, t: f64) -> RefSample {
    let dur = w1.t - w0.t;
    let tau = (t - w0.t) / dur;
    let (t2, t3) = (tau * tau, tau * tau * tau);
    let s = t3 * (10.0 - 15.0 * tau + 6.0 * t2);
    let ds = 30.0 * t2 * (1.0 - 2.0 * tau + t2) / dur;
    let dds = 60.0 * tau * (1.0 - 3.0 * tau + 2.0 * t2) / (dur * dur);
    let ddds = 60.0 * (1.0 - 6.0 * tau + 6.0 * t2) / (dur * dur * dur);
    let mut r = RefSample::default();
    for i in 0..3 {
        let d = w1.p[i] - w0.p[i];
        r.p[i] = w0.p[i] + d * s;
        r.v[i] = d * ds;
        r.a[i] = d * dds;
        r.j[i] = d * ddds;
    }
    let dpsi = w1.psi - w0.psi;
    r.psi = w0.psi + dpsi * s;
    r.dpsi = dpsi * ds;
    r.ddpsi = dpsi * dds;
    r
}

fn check_waypoint(w: &Waypoint, prev_t: Option<f64>) -> Result<(), String> {
    let values = [
        ("t", w.t),
        ("x", w.p[0]),
        ("y", w.p[1]),
        ("z", w.p[2]),
        ("psi", w.psi),
    ];
    if let Some((name, v)) = values.iter().find(|(_, v)| !v.is_finite()) {
        return Err(format!("`{name}` is not a finite number: {v}"));
    }
    if w.t < 0.0 {
        return Err(format!("`t` must be >= 0, got {}", w.t));
    }
    if let Some(p) = prev_t
        && w.t <= p
    {
        return Err(format!("`t` must increase strictly: {} follows {p}", w.t));
    }
    Ok(())
}

fn read_waypoints(input: impl std::io::Read, path: &Path) -> Result<Vec<Waypoint>, ReferenceError> {
    let fmt = |message: String| ReferenceError::Format {
        path: path.to_owned(),
        message,
    };
    let mut rdr = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(input);
    let header = rdr.headers().map_err(|e| fmt(e.to_string()))?.clone();
    let expected = ["t", "x", "y", "z", "psi"];
    if header.iter().ne(expected) {
        return Err(fmt(format!(
            "the header must be `t,x,y,z,psi`, found `{}`",
            header.iter().collect::<Vec<_>>().join(",")
        )));
    }
    let mut points: Vec<Waypoint> = Vec::new();
    for record in rdr.records() {
        let record = record.map_err(|e| {
            let line = e.position().map_or(0, |p| p.line());
            ReferenceError::Line {
                path: path.to_owned(),
                line,
                message: e.to_string(),
            }
        })?;
        let line = record.position().map_or(0, |p| p.line());
        let bad = |message: String| ReferenceError::Line {
            path: path.to_owned(),
            line,
            message,
        };
        if points.len() >= MAX_WAYPOINTS {
            return Err(bad(format!("more than {MAX_WAYPOINTS} waypoints")));
        }
        let mut v = [0.0; 5];
        for (i, field) in record.iter().enumerate() {
            v[i] = field
                .parse::<f64>()
                .map_err(|_| bad(format!("`{}` is not a number: {field:?}", expected[i])))?;
        }
        let w = Waypoint {
            t: v[0],
            p: [v[1], v[2], v[3]],
            psi: v[4],
        };
        check_waypoint(&w, points.last().map(|p| p.t)).map_err(bad)?;
        points.push(w);
    }
    if points.is_empty() {
        return Err(fmt("no waypoints after the header".into()));
    }
    Ok(points)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn paper_reference_is_continuous_in_position_velocity_and_acceleration_at_the_waypoints() {
        let r = Reference::paper();
        for tw in [10.0, 20.0] {
            let (before, after) = (r.sample(tw - 1e-9), r.sample(tw));
            for i in 0..3 {
                assert!(close(before.p[i], after.p[i], 1e-9), "p[{i}] jumps at {tw}");
                assert!(close(before.v[i], after.v[i], 1e-7), "v[{i}] jumps at {tw}");
                assert!(close(before.a[i], after.a[i], 1e-6), "a[{i}] jumps at {tw}");
            }
            // At a waypoint the segment starts and ends at rest.
            assert!(after.v.iter().chain(&after.a).all(|v| v.abs() < 1e-12));
        }
        assert_eq!(r.sample(10.0).p, [0.5, 1.0, 1.0]);
    }

    #[test]
    fn quintic_derivatives_match_finite_differences() {
        let r = Reference::paper();
        let h = 1e-5;
        for t in [0.7, 3.3, 9.1, 14.2] {
            let (m, c, p) = (r.sample(t - h), r.sample(t), r.sample(t + h));
            for i in 0..3 {
                assert!(close((p.p[i] - m.p[i]) / (2.0 * h), c.v[i], 1e-8));
                assert!(close((p.v[i] - m.v[i]) / (2.0 * h), c.a[i], 1e-8));
                assert!(close((p.a[i] - m.a[i]) / (2.0 * h), c.j[i], 1e-7));
            }
        }
    }

    #[test]
    fn paper_step_targets_the_next_waypoint() {
        let r = Reference::paper_step();
        assert_eq!(r.sample(0.0).p, [0.5, 1.0, 1.0]);
        assert_eq!(r.sample(9.999).p, [0.5, 1.0, 1.0]);
        assert_eq!(r.sample(10.0).p, [0.0, 0.0, 1.0]);
        assert_eq!(r.sample(25.0).p, [0.0, 0.0, 1.0]);
        assert_eq!(r.sample(3.0).v, [0.0; 3]);
        assert_eq!(r.start().p, [0.0; 3]);
    }

    #[test]
    fn a_csv_file_gives_the_same_reference_as_the_paper_waypoints() {
        let mut f = tempfile::NamedTempFile::new().unwrap();
        writeln!(f, "t,x,y,z,psi\n0,0,0,0,0\n10, 0.5, 1, 1, 0\n20,0,0,1,0").unwrap();
        let r = Reference::parse(f.path().to_str().unwrap()).unwrap();
        for t in [0.0, 2.5, 10.0, 13.0, 40.0] {
            assert_eq!(r.sample(t), Reference::paper().sample(t));
        }
    }

    #[test]
    fn bad_waypoint_files_are_refused_with_the_line_and_column_named() {
        for (body, expect) in [
            ("t,x,y,z\n0,0,0,0\n", "header"),
            ("t,x,y,z,psi\n", "no waypoints"),
            (
                "t,x,y,z,psi\n0,0,0,0,0\n1,0,abc,0,0\n",
                "line 3: `y` is not a number",
            ),
            (
                "t,x,y,z,psi\n0,0,0,0,0\n1,0,0,NaN,0\n",
                "line 3: `z` is not a finite",
            ),
            (
                "t,x,y,z,psi\n0,0,0,0,0\n0,1,0,0,0\n",
                "line 3: `t` must increase",
            ),
            ("t,x,y,z,psi\n-1,0,0,0,0\n", "`t` must be >= 0"),
            ("t,x,y,z,psi\n0,0,0,0\n", "line 2"),
        ] {
            let mut f = tempfile::NamedTempFile::new().unwrap();
            write!(f, "{body}").unwrap();
            let err = Reference::parse(f.path().to_str().unwrap())
                .unwrap_err()
                .to_string();
            assert!(err.contains(expect), "{body:?}: {err}");
        }
        let err = Reference::parse("/nonexistent/ref.csv")
            .unwrap_err()
            .to_string();
        assert!(err.contains("/nonexistent/ref.csv"), "{err}");
    }
}
