//! Reference trajectories with analytic derivatives (position to jerk) and the desired yaw.

use serde::{Deserialize, Serialize};

/// Desired position and its derivatives at one instant, world frame, z up.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Reference {
    pub position: [f64; 3],
    pub velocity: [f64; 3],
    pub acceleration: [f64; 3],
    pub jerk: [f64; 3],
    /// psi_d and its first two derivatives
    pub yaw: [f64; 3],
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Path {
    /// The paper's helix P_d = [a t cos(w t), a t sin(w t), c t] (paper: a = w = 1/2, c = 1/10).
    Helix { radius_rate: f64, angular_rate: f64, climb_rate: f64 },
    /// Hold a point.
    Hover { position: [f64; 3] },
    /// Circle of `radius` around `centre` at height centre[2], starting at angle 0.
    Circle { centre: [f64; 3], radius: f64, angular_rate: f64 },
    /// Figure-8 (lemniscate of Gerono): x = a sin(w t), y = b sin(2 w t) / 2, at height `height`.
    Figure8 { amplitude_x: f64, amplitude_y: f64, angular_rate: f64, height: f64 },
    /// Jump from `from` to `to` at `time`.
    Step { from: [f64; 3], to: [f64; 3], time: f64 },
    /// Through `points`, one every `segment_time` seconds, stopping at each: every segment is the
    /// rest-to-rest minimum-snap polynomial (7th order, velocity, acceleration and jerk zero at
    /// both ends), so the path is smooth up to jerk. Holds the last point afterwards.
    Waypoints { points: Vec<[f64; 3]>, segment_time: f64 },
}

/// The rest-to-rest minimum-snap blend s(tau) on [0, 1] and its first three derivatives.
fn min_snap(tau: f64) -> [f64; 4] {
    let t = tau.clamp(0.0, 1.0);
    let (t2, t3) = (t * t, t * t * t);
    let (t4, t5, t6, t7) = (t3 * t, t3 * t2, t3 * t3, t3 * t3 * t);
    [
        35.0 * t4 - 84.0 * t5 + 70.0 * t6 - 20.0 * t7,
        140.0 * t3 - 420.0 * t4 + 420.0 * t5 - 140.0 * t6,
        420.0 * t2 - 1680.0 * t3 + 2100.0 * t4 - 840.0 * t5,
        840.0 * t - 5040.0 * t2 + 8400.0 * t3 - 4200.0 * t4,
    ]
}

impl Path {
    pub fn paper_helix() -> Path {
        Path::Helix { radius_rate: 0.5, angular_rate: 0.5, climb_rate: 0.1 }
    }
}

/// A path plus the desired yaw psi_d(t) = yaw + yaw_rate t.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Trajectory {
    pub path: Path,
    #[serde(default)]
    pub yaw: f64,
    #[serde(default)]
    pub yaw_rate: f64,
}

impl Trajectory {
    pub fn paper() -> Trajectory {
        Trajectory { path: Path::paper_helix(), yaw: 0.0, yaw_rate: 0.0 }
    }

    pub fn sample(&self, t: f64) -> Reference {
        let mut r = match self.path.clone() {
            Path::Helix { radius_rate: a, angular_rate: w, climb_rate: c } => {
                let (s, co) = (w * t).sin_cos();
                Reference {
                    position: [a * t * co, a * t * s, c * t],
                    velocity: [a * co - a * w * t * s, a * s + a * w * t * co, c],
                    acceleration: [-2.0 * a * w * s - a * w * w * t * co, 2.0 * a * w * co - a * w * w * t * s, 0.0],
                    jerk: [-3.0 * a * w * w * co + a * w * w * w * t * s, -3.0 * a * w * w * s - a * w * w * w * t * co, 0.0],
                    yaw: [0.0; 3],
                }
            }
            Path::Hover { position } => Reference { position, ..Reference::default() },
            Path::Circle { centre, radius: r, angular_rate: w } => {
                let (s, co) = (w * t).sin_cos();
                Reference {
                    position: [centre[0] + r * co, centre[1] + r * s, centre[2]],
                    velocity: [-r * w * s, r * w * co, 0.0],
                    acceleration: [-r * w * w * co, -r * w * w * s, 0.0],
                    jerk: [r * w * w * w * s, -r * w * w * w * co, 0.0],
                    yaw: [0.0; 3],
                }
            }
            Path::Figure8 { amplitude_x: a, amplitude_y: b, angular_rate: w, height } => {
                let (s1, c1) = (w * t).sin_cos();
                let (s2, c2) = (2.0 * w * t).sin_cos();
                Reference {
                    position: [a * s1, b * s2 / 2.0, height],
                    velocity: [a * w * c1, b * w * c2, 0.0],
                    acceleration: [-a * w * w * s1, -2.0 * b * w * w * s2, 0.0],
                    jerk: [-a * w * w * w * c1, -4.0 * b * w * w * w * c2, 0.0],
                    yaw: [0.0; 3],
                }
            }
            Path::Step { from, to, time } => Reference { position: if t < time { from } else { to }, ..Reference::default() },
            Path::Waypoints { points, segment_time } => {
                let last = points.len().saturating_sub(1);
                let segment = ((t / segment_time).floor().max(0.0) as usize).min(last.saturating_sub(1));
                let (a, b) = (points.get(segment).copied().unwrap_or_default(), points.get(segment + 1).copied().unwrap_or_default());
                if last == 0 || t >= segment_time * last as f64 {
                    Reference { position: points.last().copied().unwrap_or_default(), ..Reference::default() }
                } else {
                    let [s0, s1, s2, s3] = min_snap((t - segment as f64 * segment_time) / segment_time);
                    let d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
                    let k = 1.0 / segment_time;
                    Reference {
                        position: std::array::from_fn(|i| a[i] + d[i] * s0),
                        velocity: std::array::from_fn(|i| d[i] * s1 * k),
                        acceleration: std::array::from_fn(|i| d[i] * s2 * k * k),
                        jerk: std::array::from_fn(|i| d[i] * s3 * k * k * k),
                        yaw: [0.0; 3],
                    }
                }
            }
        };
        r.yaw = [self.yaw + self.yaw_rate * t, self.yaw_rate, 0.0];
        r
    }
}

/// The reference at every step of a trial, 0 to `steps` (the final sample included), each at
/// its step's start time (integer nanoseconds to seconds, as everywhere in the bench): what a
/// controller follows and what a trial is judged against. Made from the scenario's trajectory
/// ([`ReferenceTable::sample`]) or received from the plant in its plan, value for value the same,
/// so the run is the same either way.
#[derive(Clone, Debug, PartialEq)]
pub struct ReferenceTable {
    step_ns: u64,
    rows: Vec<Reference>,
}

impl ReferenceTable {
    /// `trajectory` at steps 0..=`steps` of `step_ns` nanoseconds.
    pub fn sample(trajectory: &Trajectory, step_ns: u64, steps: u64) -> ReferenceTable {
        let rows = (0..=steps).map(|k| trajectory.sample((k * step_ns) as f64 * 1e-9)).collect();
        ReferenceTable { step_ns, rows }
    }

    /// A table of given rows (one per step, the final sample included); None if empty.
    pub fn from_rows(step_ns: u64, rows: Vec<Reference>) -> Option<ReferenceTable> {
        (!rows.is_empty()).then_some(ReferenceTable { step_ns, rows })
    }

    /// The reference at `step` (the last row past the end: the trial's end holds).
    pub fn at(&self, step: usize) -> &Reference {
        let last = self.rows.len().saturating_sub(1);
        // `from_rows` and `sample` never make an empty table.
        &self.rows[step.min(last)]
    }

    pub fn rows(&self) -> &[Reference] {
        &self.rows
    }

    pub fn step_ns(&self) -> u64 {
        self.step_ns
    }

    /// The control steps of the trial (one row fewer: the final sample has no step).
    pub fn steps(&self) -> u64 {
        self.rows.len() as u64 - 1
    }
}

impl Reference {
    /// Its 15 numbers in wire order: position, velocity, acceleration, jerk (x, y, z each),
    /// yaw and its first two derivatives.
    pub const LEN: usize = 15;

    pub fn to_array(&self) -> [f64; Reference::LEN] {
        let mut a = [0.0; Reference::LEN];
        for (i, v) in self.position.iter().chain(&self.velocity).chain(&self.acceleration).chain(&self.jerk).chain(&self.yaw).enumerate() {
            a[i] = *v;
        }
        a
    }

    pub fn from_array(a: &[f64; Reference::LEN]) -> Reference {
        let three = |i: usize| [a[i], a[i + 1], a[i + 2]];
        Reference { position: three(0), velocity: three(3), acceleration: three(6), jerk: three(9), yaw: three(12) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_table_is_the_trajectory_at_each_step_and_its_rows_round_trip() {
        let traj = Trajectory::paper();
        let t = ReferenceTable::sample(&traj, 1_000_000, 45_000);
        assert_eq!(t.rows().len(), 45_001);
        assert_eq!(t.steps(), 45_000);
        assert_eq!(*t.at(12_345), traj.sample((12_345u64 * 1_000_000) as f64 * 1e-9));
        assert_eq!(*t.at(99_999), *t.at(45_000));
        let r = *t.at(777);
        assert_eq!(Reference::from_array(&r.to_array()), r);
        assert!(ReferenceTable::from_rows(1, vec![]).is_none());
    }

    /// Central differences of the sampled path agree with the analytic derivatives.
    fn check_derivatives(traj: &Trajectory) {
        let h = 1e-5;
        for &t in &[0.0, 0.7, 3.1, 12.0, 44.9] {
            let (a, b, c) = (traj.sample(t - h), traj.sample(t), traj.sample(t + h));
            for i in 0..3 {
                let num_v = (c.position[i] - a.position[i]) / (2.0 * h);
                let num_a = (c.velocity[i] - a.velocity[i]) / (2.0 * h);
                let num_j = (c.acceleration[i] - a.acceleration[i]) / (2.0 * h);
                assert!((num_v - b.velocity[i]).abs() < 1e-6, "{traj:?} v{i} at {t}");
                assert!((num_a - b.acceleration[i]).abs() < 1e-6, "{traj:?} a{i} at {t}");
                assert!((num_j - b.jerk[i]).abs() < 1e-6, "{traj:?} j{i} at {t}");
            }
        }
    }

    #[test]
    fn analytic_derivatives_are_right() {
        check_derivatives(&Trajectory::paper());
        check_derivatives(&Trajectory { path: Path::Circle { centre: [1.0, 2.0, 3.0], radius: 2.0, angular_rate: 0.7 }, yaw: 0.0, yaw_rate: 0.0 });
        check_derivatives(&Trajectory { path: Path::Figure8 { amplitude_x: 2.0, amplitude_y: 1.0, angular_rate: 0.4, height: 1.0 }, yaw: 0.3, yaw_rate: 0.1 });
    }

    #[test]
    fn waypoints_pass_through_each_point_at_rest_and_are_smooth() {
        let traj = Trajectory {
            path: Path::Waypoints { points: vec![[0.0, 0.0, 1.0], [2.0, 1.0, 1.5], [2.0, -1.0, 2.0]], segment_time: 5.0 },
            yaw: 0.0,
            yaw_rate: 0.0,
        };
        for (k, p) in [[0.0, 0.0, 1.0], [2.0, 1.0, 1.5], [2.0, -1.0, 2.0]].iter().enumerate() {
            let r = traj.sample(5.0 * k as f64);
            assert_eq!(r.position, *p);
            assert!(r.velocity.iter().chain(&r.acceleration).chain(&r.jerk).all(|v| v.abs() < 1e-12), "{r:?}");
        }
        assert_eq!(traj.sample(60.0).position, [2.0, -1.0, 2.0]);
        let h = 1e-5;
        for &t in &[0.7, 3.1, 5.0 + 1e-3, 7.7] {
            let (a, b, c) = (traj.sample(t - h), traj.sample(t), traj.sample(t + h));
            for i in 0..3 {
                assert!(((c.position[i] - a.position[i]) / (2.0 * h) - b.velocity[i]).abs() < 1e-6);
                assert!(((c.velocity[i] - a.velocity[i]) / (2.0 * h) - b.acceleration[i]).abs() < 1e-6);
                assert!(((c.acceleration[i] - a.acceleration[i]) / (2.0 * h) - b.jerk[i]).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn paper_helix_matches_the_paper_formula() {
        let r = Trajectory::paper().sample(10.0);
        assert!((r.position[0] - 5.0 * 5.0f64.cos()).abs() < 1e-12);
        assert!((r.position[1] - 5.0 * 5.0f64.sin()).abs() < 1e-12);
        assert!((r.position[2] - 1.0).abs() < 1e-12);
    }
}
