// The AVX-512 subsets the sixteen-lane code is compiled for and asks the CPU
// for, written once. Included by `simd/mod.rs` and by `build.rs` (which tells
// the tests whether the building machine has them), and read by `.ci/run`
// (which skips the AVX-512 tests without them), so that what the tests
// expect, what the renderer detects and what it is compiled for cannot drift
// apart.

/// `avx512_features!(detect)`: whether the running CPU has the AVX-512
/// subsets the sixteen-lane code uses. `avx512_features! { fn ... }`: that
/// function, compiled for them (calling it is unsafe; check `detect` first).
macro_rules! avx512_features {
    (detect) => {
        std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx512vl")
            && std::arch::is_x86_feature_detected!("avx512bw")
            && std::arch::is_x86_feature_detected!("avx512dq")
    };
    ($(#[$m:meta])* fn $($item:tt)*) => {
        $(#[$m])*
        #[target_feature(enable = "avx512f,avx512vl,avx512bw,avx512dq")]
        fn $($item)*
    };
}
