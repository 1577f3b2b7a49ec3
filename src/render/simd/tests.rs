use super::avx2::Avx2;
use super::*;

/// The lane types agree with scalar arithmetic, lane by lane.
fn agrees<S: Simd>() {
    let w = S::W;
    let a: Vec<f32> = (0..w).map(|i| i as f32 * 0.75 - 3.0).collect();
    let b: Vec<f32> = (0..w).map(|i| 1.0 + i as f32 * 0.5).collect();
    let (fa, fb) = (S::F::load(&a), S::F::load(&b));
    type Case<F> = (&'static str, F, fn(f32, f32) -> f32);
    let ops: [Case<S::F>; 6] = [
        ("add", fa + fb, |x, y| x + y),
        ("sub", fa - fb, |x, y| x - y),
        ("mul", fa * fb, |x, y| x * y),
        ("div", fa / fb, |x, y| x / y),
        ("min", fa.min(fb), f32::min),
        ("max", fa.max(fb), f32::max),
    ];
    for (name, v, f) in ops {
        for i in 0..w {
            assert_eq!(v.lane(i), f(a[i], b[i]), "{name} lane {i}");
        }
    }
    let m = fa.lt(fb);
    let sel = S::F::select(m, fa, fb);
    for i in 0..w {
        assert_eq!((m.bits() >> i) & 1 == 1, a[i] < b[i]);
        assert_eq!(sel.lane(i), if a[i] < b[i] { a[i] } else { b[i] });
        assert_eq!((-fa).copysign(fb).lane(i), a[i].abs());
        assert_eq!(fa.abs().lane(i), a[i].abs());
    }
    let bits = 0b1011 & ((1u64 << w) - 1) as u32;
    assert_eq!(S::M::from_bits(bits).bits(), bits);
    let u: Vec<u32> = (0..w as u32).map(|i| i.wrapping_mul(0x9e37_79b9)).collect();
    let fu = S::U::load(&u);
    let table: Vec<u32> = (0..100).map(|i| i * 7).collect();
    let idx = S::U::iota() * S::U::splat(3);
    let iota: Vec<u32> = (0..w as u32).collect();
    let iota = S::U::load(&iota);
    // SAFETY: 3·15 < 100.
    let g = unsafe { idx.gather(&table) };
    for (i, &x) in u.iter().enumerate() {
        assert_eq!((fu * fu).lane(i), x.wrapping_mul(x));
        assert_eq!((fu >> 7).lane(i), x >> 7);
        assert_eq!((fu << 3).lane(i), x << 3);
        assert_eq!((fu ^ S::U::splat(0xabcd)).lane(i), x ^ 0xabcd);
        assert_eq!(g.lane(i), 21 * i as u32);
        assert_eq!(iota.lane(i), i as u32);
        assert_eq!(fu.reverse_bits().lane(i), x.reverse_bits());
        let y = S::U::splat(0x8000_1234);
        assert_eq!(
            (fu.lt(y).bits() >> i) & 1 == 1,
            x < 0x8000_1234,
            "unsigned lt lane {i}"
        );
        assert_eq!(S::F::splat(3.99).to_u32().lane(i), 3);
        assert_eq!(S::U::splat(1234).to_f32().lane(i), 1234.0);
        let table = [0.5, -1.25, 7.0, 3.0];
        let k = (i * 7 + i / 4) % 4;
        let ks: Vec<u32> = (0..w).map(|j| ((j * 7 + j / 4) % 4) as u32).collect();
        assert_eq!(S::F::pick4(&table, S::U::load(&ks)).lane(i), table[k]);
        // Reversed indices pick the table's lanes backwards.
        let back = S::U::splat(w as u32 - 1) - S::U::iota();
        assert_eq!(back.permute(fu).lane(i), u[w - 1 - i]);
        // Fused: one rounding, as f32::mul_add.
        let c = S::F::splat(0.1);
        assert_eq!(c.sub_mul(fa, fb).lane(i), (-a[i]).mul_add(b[i], 0.1));
    }
    // The Sobol points of lanes are the scalar sampler's (bit by bit), and
    // the pair alone is the set's first pair.
    use crate::render::sampler::lanes::{sobol_2d, sobol_4d, sobol_4d1};
    for start in (0..1u32 << 17).step_by(997) {
        let index: Vec<u32> = (0..w as u32).map(|l| start + l * 4099).collect();
        let key = 0x9e37_79b9u32.wrapping_mul(start | 1);
        for set in 0..3 {
            let v = sobol_4d::<S>(S::U::splat(key), S::U::load(&index), S::U::splat(set));
            let pair = sobol_2d::<S>(S::U::splat(key), S::U::load(&index), S::U::splat(set));
            for (l, &ix) in index.iter().enumerate() {
                let want = sobol_4d1(key, ix, set);
                assert_eq!([pair[0].lane(l), pair[1].lane(l)], [want[0], want[1]]);
                for d in 0..4 {
                    assert_eq!(
                        v[d].lane(l),
                        want[d],
                        "index {ix}, set {set}, dimension {d}"
                    );
                }
            }
        }
    }
}

#[test]
fn avx2_lanes_agree_with_scalar_arithmetic() {
    agrees::<Avx2>();
    agrees::<scalar::Scalar>();
}

#[cfg(target_arch = "x86_64")]
#[test]
#[cfg_attr(not(host_avx512), ignore = "this CPU has no AVX-512")]
fn avx512_lanes_agree_with_scalar_arithmetic() {
    super::avx512_features! {
        fn run() {
            agrees::<avx512::Avx512>();
        }
    }
    assert!(crate::render::Lanes::avx512(), "this CPU has no AVX-512");
    // SAFETY: the CPU has the features `run` is compiled for.
    unsafe { run() };
}
