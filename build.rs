//! Tells the tests what the building machine's CPU can run: tests of the
//! sixteen-lane (AVX-512) kernels are built ignored where it has no
//! AVX-512, so the summary shows them skipped rather than passed. (The
//! features are those `render::Lanes::avx512` asks of the running CPU: the
//! list is the renderer's own, included.)

#[cfg(target_arch = "x86_64")]
include!("src/render/simd/features.rs");

fn main() {
    println!("cargo::rustc-check-cfg=cfg(host_avx512)");
    println!("cargo::rerun-if-changed=build.rs");
    #[cfg(target_arch = "x86_64")]
    {
        let native = std::env::var("HOST").ok() == std::env::var("TARGET").ok();
        if native && avx512_features!(detect) {
            println!("cargo::rustc-cfg=host_avx512");
        }
    }
}
