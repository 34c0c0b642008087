//! Box representation helpers shared by the kernels.

/// Number of values per box row.
pub const BOX_DIM: usize = 7;

/// A box's BEV footprint prepared for clipping: centre, half-extents, rotation.
#[derive(Debug, Clone, Copy)]
pub struct Bev {
    /// Centre x (m).
    pub cx: f64,
    /// Centre y (m).
    pub cy: f64,
    /// Half extent along the heading (m).
    pub hx: f64,
    /// Half extent across the heading (m).
    pub hy: f64,
    /// cos(heading).
    pub c: f64,
    /// sin(heading).
    pub s: f64,
}

impl Bev {
    /// From a 7-value box row.
    #[inline]
    pub fn from_row(b: &[f64]) -> Self {
        Bev { cx: b[0], cy: b[1], hx: 0.5 * b[3], hy: 0.5 * b[4], c: b[6].cos(), s: b[6].sin() }
    }

    /// BEV area (m^2).
    #[inline]
    pub fn area(&self) -> f64 {
        4.0 * self.hx * self.hy
    }

    /// The four corners, counter-clockwise, relative to `(ox, oy)` (recentring keeps
    /// precision at large coordinates).
    #[inline]
    pub fn corners_rel(&self, ox: f64, oy: f64) -> [[f64; 2]; 4] {
        let (c, s, hx, hy) = (self.c, self.s, self.hx, self.hy);
        let dx = self.cx - ox;
        let dy = self.cy - oy;
        let loc = [[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]];
        let mut out = [[0.0; 2]; 4];
        for (o, l) in out.iter_mut().zip(loc.iter()) {
            o[0] = dx + c * l[0] - s * l[1];
            o[1] = dy + s * l[0] + c * l[1];
        }
        out
    }

    /// Axis-aligned bounding rectangle `[xmin, ymin, xmax, ymax]` in absolute coordinates.
    #[inline]
    pub fn aabb(&self) -> [f64; 4] {
        let ex = (self.c * self.hx).abs() + (self.s * self.hy).abs();
        let ey = (self.s * self.hx).abs() + (self.c * self.hy).abs();
        [self.cx - ex, self.cy - ey, self.cx + ex, self.cy + ey]
    }
}

/// The 8 corners of a 3D box in the LiDAR frame: 0-3 bottom (counter-clockwise seen from
/// above, starting at +x+y), 4-7 top in the same order.
pub fn corners_3d(b: &[f64]) -> [[f64; 3]; 8] {
    let bev = Bev::from_row(b);
    let c2 = bev.corners_rel(0.0, 0.0);
    let z0 = b[2] - 0.5 * b[5];
    let z1 = b[2] + 0.5 * b[5];
    let mut out = [[0.0; 3]; 8];
    for i in 0..4 {
        out[i] = [c2[i][0], c2[i][1], z0];
        out[i + 4] = [c2[i][0], c2[i][1], z1];
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn corners_of_axis_aligned_box() {
        let c = corners_3d(&[1.0, 2.0, 3.0, 4.0, 2.0, 1.0, 0.0]);
        assert_eq!(c[0], [3.0, 3.0, 2.5]);
        assert_eq!(c[2], [-1.0, 1.0, 2.5]);
        assert_eq!(c[6], [-1.0, 1.0, 3.5]);
    }

    #[test]
    fn aabb_contains_corners() {
        let b = Bev::from_row(&[10.0, -5.0, 0.0, 4.0, 1.5, 1.0, 0.7]);
        let a = b.aabb();
        for p in b.corners_rel(0.0, 0.0) {
            assert!(p[0] >= a[0] - 1e-12 && p[0] <= a[2] + 1e-12);
            assert!(p[1] >= a[1] - 1e-12 && p[1] <= a[3] + 1e-12);
        }
    }
}
