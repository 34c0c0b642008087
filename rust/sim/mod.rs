//! The LiDAR + camera simulator behind `wlst simulate` (pure Rust, no pyo3).
//!
//! * [`scene`]: the world (heightfield ground, yaw-oriented boxes, BVH) and ray queries;
//! * [`lidar`]: a spinning multi-beam LiDAR with range noise, dropout and intensity;
//! * [`camera`]: a pinhole camera rendering with per-object visibility statistics.
//!
//! Frame: the simulator's world frame, metres, +z up, the ground near `z = 0` under the
//! sensor; the Python writer (`wlst.sim`) maps it to each preset's LiDAR frame.

pub mod camera;
pub mod lidar;
pub mod scene;

/// The splitmix64 finaliser: a bijective 64-bit mixer.
#[inline]
pub fn splitmix64(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

/// Counter-based random numbers for one ray: a pure function of `(seed, a, b)` and the
/// number of draws, so results never depend on thread scheduling.
#[derive(Debug, Clone)]
pub struct RayRng {
    state: u64,
}

impl RayRng {
    /// The stream of ray `(a, b)` under `seed`.
    #[inline]
    pub fn new(seed: u64, a: u64, b: u64) -> Self {
        let s = splitmix64(seed ^ splitmix64(a.wrapping_mul(0x1000_0000_01B3) ^ splitmix64(b)));
        RayRng { state: s }
    }

    /// Next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        splitmix64(self.state)
    }

    /// Uniform in `[0, 1)`.
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Standard normal (Box-Muller).
    #[inline]
    pub fn gauss(&mut self) -> f64 {
        self.gauss_pair().0
    }

    /// Two independent standard normals (one Box-Muller draw).
    #[inline]
    pub fn gauss_pair(&mut self) -> (f64, f64) {
        let u1 = 1.0 - self.uniform(); // (0, 1]
        let u2 = self.uniform();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        (r * c, r * s)
    }
}

#[cfg(test)]
mod tests {
    use super::RayRng;

    #[test]
    fn ray_rng_moments_and_independence() {
        let n = 200_000;
        let mut s = 0.0;
        let mut s2 = 0.0;
        let mut u = 0.0;
        for i in 0..n {
            let mut r = RayRng::new(42, i / 1000, i % 1000);
            u += r.uniform();
            let g = r.gauss();
            s += g;
            s2 += g * g;
        }
        let n = n as f64;
        assert!((u / n - 0.5).abs() < 0.005);
        assert!((s / n).abs() < 0.01);
        assert!((s2 / n - 1.0).abs() < 0.02);
        // The pair's two values are uncorrelated standard normals.
        let (mut sxy, mut sy2) = (0.0, 0.0);
        for i in 0..100_000u64 {
            let (x, y) = RayRng::new(7, i, 0).gauss_pair();
            sxy += x * y;
            sy2 += y * y;
        }
        assert!((sxy / 1e5).abs() < 0.01 && (sy2 / 1e5 - 1.0).abs() < 0.02);
        let mut a = RayRng::new(1, 2, 3);
        let mut b = RayRng::new(1, 3, 2);
        assert_ne!(a.next_u64(), b.next_u64());
    }
}
