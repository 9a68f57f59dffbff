//! World-frame disturbance forces that drive the FMU's wind_force inputs. Pure functions of
//! time (and a seed): the same scenario gives the same force at the same step on every run and
//! every transport. They belong to the plant: the controller never sees them.

/// The paper's wind (section 5): d_f = [0.1 sin(0.1 pi t), 0.15 cos(0.1 pi t), 0.12 cos(0.1 pi t)] N.
pub fn paper_wind(t: f64) -> [f64; 3] {
    let w = 0.1 * std::f64::consts::PI * t;
    [0.1 * w.sin(), 0.15 * w.cos(), 0.12 * w.cos()]
}

/// The world-frame disturbance over a trial.
#[derive(Clone, Debug, PartialEq)]
pub enum Wind {
    None,
    Paper,
    Constant([f64; 3]),
    /// Seeded turbulence: a mean plus a sum of sinusoids (see `gust`).
    Gust {
        mean: [f64; 3],
        modes: Vec<GustMode>,
    },
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GustMode {
    pub amplitude: [f64; 3],
    pub omega: f64,
    pub phase: [f64; 3],
}

/// xorshift64*: the small seeded generator of the project (turbulence phases, test chaos).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct XorShift(u64);

impl XorShift {
    /// Any seed works (0 included): it is mixed and forced odd.
    pub fn new(seed: u64) -> XorShift {
        XorShift(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1)
    }

    /// A generator whose state is exactly `state` (forced non-zero), for callers that keep the
    /// raw state stream of earlier versions.
    pub fn from_state(state: u64) -> XorShift {
        XorShift(state.max(1))
    }

    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.0;
        *s ^= *s >> 12;
        *s ^= *s << 25;
        *s ^= *s >> 27;
        s.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Turbulence with rms `intensity` [N] per axis spread over `modes` frequencies up to `bandwidth`
/// [rad/s] with a first-order (Dryden-like) roll-off, phases and frequencies drawn from `seed`.
pub fn gust(seed: u64, mean: [f64; 3], intensity: f64, bandwidth: f64, modes: usize) -> Wind {
    let mut rng = XorShift::new(seed);
    let n = modes.max(1);
    let mut list = Vec::with_capacity(n);
    let mut weights = Vec::with_capacity(n);
    for i in 0..n {
        // Log-spaced with jitter between bandwidth / 100 and bandwidth.
        let omega = bandwidth * 10f64.powf(-2.0 * (1.0 - (i as f64 + rng.uniform()) / n as f64));
        let w = 1.0 / (1.0 + (omega / (0.2 * bandwidth)).powi(2));
        weights.push(w);
        let tau = std::f64::consts::TAU;
        list.push(GustMode { amplitude: [0.0; 3], omega, phase: [tau * rng.uniform(), tau * rng.uniform(), tau * rng.uniform()] });
    }
    // Scale so each axis has rms `intensity`: sum of a_i^2 / 2 = intensity^2.
    let total: f64 = weights.iter().sum();
    for (m, w) in list.iter_mut().zip(&weights) {
        let a = intensity * (2.0 * w / total).sqrt();
        m.amplitude = [a, a, a];
    }
    Wind::Gust { mean, modes: list }
}

impl Wind {
    pub fn force(&self, t: f64) -> [f64; 3] {
        match self {
            Wind::None => [0.0; 3],
            Wind::Paper => paper_wind(t),
            Wind::Constant(f) => *f,
            Wind::Gust { mean, modes } => {
                let mut f = *mean;
                for m in modes {
                    for ((f, a), phase) in f.iter_mut().zip(m.amplitude).zip(m.phase) {
                        *f += a * (m.omega * t + phase).sin();
                    }
                }
                f
            }
        }
    }
}
