//! Criterion benches of the geometry kernels on generated street-scene data.
//!
//! The workloads follow `../shared/bench/peers.py` (W1/W2 IoU matrices, W3 NMS, W6
//! points in boxes, W7 the affine map) with the same sizes and distributions, drawn by a Rust RNG, so the
//! numbers are comparable in size but not bit-identical to the Python driver's data;
//! `benches/bench_geometry.py` times the very same arrays as the peers.
//! Run with `cargo bench --bench geometry`; kernels use the global rayon pool (all cores).

use std::f64::consts::PI;
use std::hint::black_box;

use _core::geometry::iou::{iou_matrix, iou_sparse, IouKind};
use _core::geometry::nms::{nms_bev, NmsParams};
use _core::geometry::points::{points_in_boxes_count, points_in_boxes_into};
use _core::geometry::segments::segment_argmax;
use _core::geometry::transform::affine_points;
use criterion::{criterion_group, criterion_main, Criterion};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

const LIDAR_HEIGHT: f64 = 1.73;

fn normal(rng: &mut StdRng) -> f64 {
    // Box-Muller (rand_distr is not a dependency).
    let u: f64 = rng.random_range(f64::EPSILON..1.0);
    let v: f64 = rng.random_range(0.0..1.0);
    (-2.0 * u.ln()).sqrt() * (2.0 * PI * v).cos()
}

fn wrap(a: f64) -> f64 {
    (a + PI).rem_euclid(2.0 * PI) - PI
}

/// `n` cars in a 70 x 80 m area (peers.random_cars).
fn random_cars(rng: &mut StdRng, n: usize) -> Vec<[f64; 7]> {
    (0..n)
        .map(|_| {
            let dz = 1.6 + 0.08 * normal(rng);
            [
                rng.random_range(0.0..70.0),
                rng.random_range(-40.0..40.0),
                -LIDAR_HEIGHT + dz / 2.0 + 0.05 * normal(rng),
                4.2 + 0.2 * normal(rng),
                1.8 + 0.08 * normal(rng),
                dz,
                rng.random_range(-PI..PI),
            ]
        })
        .collect()
}

fn jitter(rng: &mut StdRng, b: &[f64; 7], pos: f64, yaw: f64, size: f64) -> [f64; 7] {
    [
        b[0] + pos * normal(rng),
        b[1] + pos * normal(rng),
        b[2] + 0.1 * normal(rng),
        b[3] * (1.0 + size * normal(rng)),
        b[4] * (1.0 + size * normal(rng)),
        b[5] * (1.0 + size * normal(rng)),
        wrap(b[6] + yaw * normal(rng)),
    ]
}

fn flat(v: &[[f64; 7]]) -> Vec<f64> {
    v.iter().flatten().copied().collect()
}

/// W1 sparse: detections vs their jittered, shuffled ground truth.
fn w1_sparse(n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut rng = StdRng::seed_from_u64(1000 + n as u64);
    let a = random_cars(&mut rng, n);
    let mut b: Vec<[f64; 7]> = a.iter().map(|x| jitter(&mut rng, x, 0.3, 0.05, 0.03)).collect();
    for i in (1..b.len()).rev() {
        let j = rng.random_range(0..=i);
        b.swap(i, j);
    }
    (flat(&a), flat(&b))
}

/// W1 dense: two draws of `n` boxes around 50 centres.
fn w1_dense(n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut rng = StdRng::seed_from_u64(7 * n as u64 + 1);
    let centres = random_cars(&mut rng, 50);
    let draw = |rng: &mut StdRng| -> Vec<[f64; 7]> {
        (0..n)
            .map(|_| {
                let k = rng.random_range(0..50);
                jitter(rng, &centres[k], 0.5, 0.2, 0.05)
            })
            .collect()
    };
    let a = draw(&mut rng);
    let b = draw(&mut rng);
    (flat(&a), flat(&b))
}

/// W3: 3500 proposals around 150 objects (10 % flipped by pi) and 1500 background boxes.
fn w3(n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut rng = StdRng::seed_from_u64(3);
    let objs = random_cars(&mut rng, 150);
    let n_bg = 1500.min(n);
    let mut boxes = Vec::with_capacity(n);
    let mut scores = Vec::with_capacity(n);
    for _ in 0..n - n_bg {
        let o = &objs[rng.random_range(0..objs.len())];
        let mut p = jitter(&mut rng, o, 0.35, 0.1, 0.05);
        if rng.random_range(0.0..1.0) < 0.1 {
            p[6] = wrap(p[6] + PI);
        }
        let d2 = (p[0] - o[0]).powi(2) + (p[1] - o[1]).powi(2);
        scores.push(0.3 + 0.7 * (-d2 / 0.5).exp() * rng.random_range(0.7..1.0));
        boxes.push(p);
    }
    for b in random_cars(&mut rng, n_bg) {
        boxes.push(b);
        scores.push(rng.random_range(0.0..0.4));
    }
    (flat(&boxes), scores)
}

/// W6: 120,000 float32 points (x, y, z, intensity) and 50 cars: about 12 % of the points
/// on the cars, the rest on the ground and a wall ring up to 70 m.
fn w6() -> (Vec<f32>, Vec<f64>) {
    let mut rng = StdRng::seed_from_u64(6);
    let mut cars = Vec::new();
    while cars.len() < 50 {
        let r: f64 = rng.random_range(5.0..60.0);
        let th: f64 = rng.random_range(-PI..PI);
        let (x, y) = (r * th.cos(), r * th.sin());
        if cars.iter().all(|c: &[f64; 7]| (c[0] - x).powi(2) + (c[1] - y).powi(2) > 5.5f64.powi(2)) {
            let mut c = random_cars(&mut rng, 1)[0];
            c[0] = x;
            c[1] = y;
            c[2] = -LIDAR_HEIGHT + c[5] / 2.0;
            cars.push(c);
        }
    }
    let mut pts = Vec::with_capacity(4 * 120_000);
    for i in 0..120_000 {
        let p = if i % 8 == 0 {
            // on (near the surface of) a car
            let c = &cars[rng.random_range(0..cars.len())];
            let (lx, ly) = (rng.random_range(-0.5..0.5) * c[3], rng.random_range(-0.5..0.5) * c[4]);
            let (s, co) = c[6].sin_cos();
            [c[0] + co * lx - s * ly, c[1] + s * lx + co * ly, c[2] + rng.random_range(-0.5..0.5) * c[5]]
        } else {
            let r: f64 = rng.random_range(2.0..70.0);
            let th: f64 = rng.random_range(-PI..PI);
            let z = if r > 55.0 { rng.random_range(-LIDAR_HEIGHT..2.0) } else { -LIDAR_HEIGHT + 0.02 * normal(&mut rng) };
            [r * th.cos(), r * th.sin(), z]
        };
        pts.extend_from_slice(&[p[0] as f32, p[1] as f32, p[2] as f32, rng.random_range(0.0..1.0)]);
    }
    (pts, flat(&cars))
}

fn bench_iou(c: &mut Criterion) {
    for (name, (a, b)) in [("sparse-1000", w1_sparse(1000)), ("sparse-200", w1_sparse(200)), ("dense-500", w1_dense(500))] {
        let (n, m) = (a.len() / 7, b.len() / 7);
        let mut out = vec![0f32; n * m];
        c.bench_function(&format!("W1 iou_bev {name}"), |bch| {
            bch.iter(|| iou_matrix(black_box(&a), black_box(&b), IouKind::Bev, &mut out))
        });
        c.bench_function(&format!("W2 iou_3d {name}"), |bch| {
            bch.iter(|| iou_matrix(black_box(&a), black_box(&b), IouKind::Iou3d, &mut out))
        });
        c.bench_function(&format!("W1 iou_sparse bev {name}"), |bch| {
            bch.iter(|| iou_sparse(black_box(&a), black_box(&b), IouKind::Bev, 0.0))
        });
    }
}

fn bench_nms(c: &mut Criterion) {
    let (boxes, scores) = w3(5000);
    let params = NmsParams { iou_threshold: 0.7, pre_max: None, post_max: None };
    c.bench_function("W3 nms_bev 5000@0.7", |bch| bch.iter(|| nms_bev(black_box(&boxes), black_box(&scores), params)));
}

fn bench_points(c: &mut Criterion) {
    let (pts, cars) = w6();
    let mut out = vec![0i32; pts.len() / 4];
    c.bench_function("W6 points_in_boxes 120k x 50", |bch| {
        bch.iter(|| points_in_boxes_into(black_box(&pts), 4, black_box(&cars), &mut out))
    });
    c.bench_function("W6 points_in_boxes_count 120k x 50", |bch| {
        bch.iter(|| points_in_boxes_count(black_box(&pts), 4, black_box(&cars)))
    });
}

/// W7: the affine map of the W6 scan (a rotation about z, a small tilt, a translation),
/// float32 in and out, other columns copied; and the pillar max-pooling's argmax over
/// (130k, 32) float32 features in 6,500 segments (rows in scan-like order: runs of 20 rows
/// share a segment).
fn bench_transform_and_segments(c: &mut Criterion) {
    let (pts, _) = w6();
    let (s, co) = 0.3f64.sin_cos();
    let m = [co, -s, 0.01, 1.5, s, co, 0.02, -2.0, 0.0, -0.01, 1.0, 0.3];
    c.bench_function("W7 affine_points 120k (keep columns)", |bch| {
        bch.iter(|| affine_points::<f32, f32>(black_box(&pts), 4, &m, true))
    });
    let mut rng = StdRng::seed_from_u64(7);
    let (n, cols, p) = (130_000usize, 32usize, 6_500usize);
    let values: Vec<f32> = (0..n * cols).map(|_| normal(&mut rng).max(0.0) as f32).collect();
    let segments: Vec<i64> = (0..n).map(|i| ((i / 20 * 7919) % p) as i64).collect();
    c.bench_function("pillar segment_argmax 130k x 32 -> 6500", |bch| {
        bch.iter(|| segment_argmax(black_box(&values), cols, black_box(&segments), p))
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).warm_up_time(std::time::Duration::from_millis(500)).measurement_time(std::time::Duration::from_secs(2));
    targets = bench_iou, bench_nms, bench_points, bench_transform_and_segments
}
criterion_main!(benches);
