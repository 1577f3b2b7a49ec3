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
