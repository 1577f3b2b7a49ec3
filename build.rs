//! Tells the tests what the building machine's CPU can run: tests of the
//! sixteen-lane (AVX-512) kernels are built ignored where it has no
//! AVX-512, so the summary shows them skipped rather than passed.

fn main() {
    println!("cargo::rustc-check-cfg=cfg(host_avx512)");
    println!("cargo::rerun-if-changed=build.rs");
    #[cfg(target_arch = "x86_64")]
    {
        let host = std::env::var("HOST").unwrap_or_default();
        let target = std::env::var("TARGET").unwrap_or_default();
        let avx512 = ["avx512f", "avx512vl", "avx512bw", "avx512dq"];
        if host == target && avx512.iter().all(|f| has(f)) {
            println!("cargo::rustc-cfg=host_avx512");
        }
    }
}

#[cfg(target_arch = "x86_64")]
fn has(feature: &str) -> bool {
    match feature {
        "avx512f" => std::arch::is_x86_feature_detected!("avx512f"),
        "avx512vl" => std::arch::is_x86_feature_detected!("avx512vl"),
        "avx512bw" => std::arch::is_x86_feature_detected!("avx512bw"),
        "avx512dq" => std::arch::is_x86_feature_detected!("avx512dq"),
        _ => false,
    }
}
