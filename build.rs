//! Tells the tests what the building machine's CPU can run: tests of the
//! sixteen-lane (AVX-512) kernels are built ignored where it has no
//! AVX-512, so the summary shows them skipped rather than passed. (The
//! features are those `render::Lanes::avx512` asks of the running CPU.)

fn main() {
    println!("cargo::rustc-check-cfg=cfg(host_avx512)");
    println!("cargo::rerun-if-changed=build.rs");
    #[cfg(target_arch = "x86_64")]
    {
        let native = std::env::var("HOST").ok() == std::env::var("TARGET").ok();
        if native
            && std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx512vl")
            && std::arch::is_x86_feature_detected!("avx512bw")
            && std::arch::is_x86_feature_detected!("avx512dq")
        {
            println!("cargo::rustc-cfg=host_avx512");
        }
    }
}
