use super::*;

#[test]
fn same_inputs_same_values() {
    fn check<S: Sampler>() {
        let mut a = S::new(42, 64);
        let mut b = S::new(42, 64);
        for (pixel, index) in [(0u32, 0u32), (17, 5), (1000, 63)] {
            a.start(pixel, index);
            b.start(pixel, index);
            for d in 0..40 {
                assert_eq!(a.get1(d), b.get1(d));
                let v = a.get1(d);
                assert!((0.0..1.0).contains(&v));
            }
        }
        // Another seed gives other values.
        let mut c = S::new(43, 64);
        a.start(3, 3);
        c.start(3, 3);
        assert!((0..8).any(|d| a.get1(d) != c.get1(d)));
    }
    check::<Independent>();
    check::<Stratified>();
    check::<Halton>();
    check::<Hammersley>();
    check::<Sobol>();
}

#[test]
fn sobol_dimension_1_is_its_direction_numbers_sum() {
    // The butterfly of `sobol_dim1_rev` against the definition: the XOR of
    // dimension 1's direction numbers (v_0 = 2^31, v_i = v_{i-1} ^ v_{i-1} >> 1)
    // over the index's set bits, for every 16-bit index.
    use crate::render::simd::scalar::U1;
    let mut v = [0u32; 16];
    v[0] = 1 << 31;
    for i in 1..16 {
        v[i] = v[i - 1] ^ (v[i - 1] >> 1);
    }
    for index in 0..1u32 << 16 {
        let sum = (0..16)
            .filter(|b| index & (1 << b) != 0)
            .fold(0u32, |acc, b| acc ^ v[b]);
        assert_eq!(
            lanes::sobol_dim1_rev(U1(index)).0,
            sum.reverse_bits(),
            "index {index}"
        );
    }
}

/// The first `n` points of (dim, dim + 1) for one pixel.
fn points<S: Sampler>(seed: u64, n: u32, pixel: u32, dim: u32) -> Vec<glam::Vec2> {
    let mut s = S::new(seed, n);
    (0..n)
        .map(|i| {
            s.start(pixel, i);
            s.get2(dim)
        })
        .collect()
}

#[test]
fn sobol_pairs_are_0_2_nets() {
    // Every elementary interval of area 2^-m (2^a × 2^b cells, a + b = m)
    // holds exactly one of the first 2^m points, in the pixel dimensions and
    // in the light point and the BSDF direction of every bounce (both pairs
    // of every set of four dimensions), for any pixel.
    for m in [4u32, 6, 8, 10] {
        let n = 1u32 << m;
        for pixel in [0u32, 5, 1234] {
            for dim in [
                dims::PIXEL,
                dims::light_point(0),
                dims::light_point(1),
                dims::light_point(3),
                dims::direction(0),
                dims::direction(1),
                dims::direction(3),
            ] {
                let pts = points::<Sobol>(9, n, pixel, dim);
                for a in 0..=m {
                    let (nx, ny) = (1u32 << a, 1u32 << (m - a));
                    let mut seen = vec![0u8; n as usize];
                    for p in &pts {
                        let cx = (p.x * nx as f32) as u32;
                        let cy = (p.y * ny as f32) as u32;
                        seen[(cy * nx + cx) as usize] += 1;
                    }
                    assert!(
                        seen.iter().all(|&c| c == 1),
                        "m {m} pixel {pixel} dim {dim}: {nx}×{ny} cells"
                    );
                }
            }
        }
    }
}

#[test]
fn stratified_puts_one_point_per_stratum() {
    for grid in [4u32, 8, 16] {
        let n = grid * grid;
        for pixel in [0u32, 77] {
            for dim in [dims::PIXEL, dims::direction(2)] {
                let pts = points::<Stratified>(3, n, pixel, dim);
                let mut seen = vec![0u8; n as usize];
                for p in &pts {
                    seen[((p.y * grid as f32) as u32 * grid + (p.x * grid as f32) as u32)
                        as usize] += 1;
                }
                assert!(seen.iter().all(|&c| c == 1), "grid {grid} dim {dim}");
            }
            // A single dimension has n strata of its own.
            let mut s = Stratified::new(3, n);
            let mut seen = vec![0u8; n as usize];
            for i in 0..n {
                s.start(pixel, i);
                seen[(s.get1(dims::roulette(1)) * n as f32) as usize] += 1;
            }
            assert!(seen.iter().all(|&c| c == 1), "1D, grid {grid}");
        }
    }
}

#[test]
fn hammersley_first_dimension_is_evenly_spaced() {
    let n = 64u32;
    let mut s = Hammersley::new(5, n);
    let mut seen = vec![0u8; n as usize];
    for i in 0..n {
        s.start(12, i);
        seen[(s.get1(0) * n as f32) as usize] += 1;
    }
    assert!(seen.iter().all(|&c| c == 1));
}

/// L2-star discrepancy of a 2D point set (Warnock's formula).
fn l2_star(pts: &[glam::Vec2]) -> f64 {
    let n = pts.len() as f64;
    let p: Vec<(f64, f64)> = pts.iter().map(|p| (p.x as f64, p.y as f64)).collect();
    let a: f64 = p.iter().map(|&(x, y)| (1.0 - x * x) * (1.0 - y * y)).sum();
    let mut b = 0.0;
    for &(xi, yi) in &p {
        for &(xj, yj) in &p {
            b += (1.0 - xi.max(xj)) * (1.0 - yi.max(yj));
        }
    }
    (1.0 / 9.0 - a / (2.0 * n) + b / (n * n)).max(0.0).sqrt()
}

#[test]
fn low_discrepancy_beats_independent_points() {
    // Averaged over pixels, in the pixel dimensions and in a bounce's
    // direction dimensions, at 256 and 1024 points.
    for n in [256u32, 1024] {
        for dim in [dims::PIXEL, dims::direction(0)] {
            let avg = |f: &dyn Fn(u32) -> Vec<glam::Vec2>| {
                (0..4).map(|px| l2_star(&f(px))).sum::<f64>() / 4.0
            };
            let independent = avg(&|px| points::<Independent>(1, n, px, dim));
            for (name, d) in [
                ("stratified", avg(&|px| points::<Stratified>(1, n, px, dim))),
                ("halton", avg(&|px| points::<Halton>(1, n, px, dim))),
                ("hammersley", avg(&|px| points::<Hammersley>(1, n, px, dim))),
                ("sobol", avg(&|px| points::<Sobol>(1, n, px, dim))),
            ] {
                assert!(
                    d < 0.5 * independent,
                    "{name} at n = {n}, dim {dim}: L2* {d:.2e} vs independent {independent:.2e}"
                );
            }
        }
    }
}
