//! World-frame disturbance forces that drive the FMU's wind_force inputs. Pure functions of
//! time (and a seed): the same scenario gives the same force on every run and every transport.

/// The paper's wind (section 5): d_f = [0.1 sin(0.1 pi t), 0.15 cos(0.1 pi t), 0.12 cos(0.1 pi t)] N.
pub fn paper_wind(t: f64) -> [f64; 3] {
    let w = 0.1 * std::f64::consts::PI * t;
    [0.1 * w.sin(), 0.15 * w.cos(), 0.12 * w.cos()]
}
