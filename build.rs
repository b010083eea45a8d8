//! Build script: enables the AVX-512 builds of the VSA-OGM kernels (cfg
//! `vsa_avx512`, also forced by the cargo feature `avx512`) when the
//! compiler is new enough to have stable AVX-512 target features (Rust
//! >= 1.89). The kernels still check the CPU at run time.

use std::process::Command;

fn main() {
    println!("cargo::rustc-check-cfg=cfg(vsa_avx512)");
    println!("cargo:rerun-if-env-changed=RUSTC");
    let rustc = std::env::var("RUSTC").unwrap_or_else(|_| "rustc".into());
    let minor = Command::new(rustc)
        .arg("--version")
        .output()
        .ok()
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .and_then(|v| {
            // "rustc 1.95.0 (...)"
            let version = v.split_whitespace().nth(1)?.to_owned();
            let mut parts = version.split('.');
            let major: u32 = parts.next()?.parse().ok()?;
            let minor: u32 = parts.next()?.parse().ok()?;
            (major == 1).then_some(minor)
        });
    if minor.is_some_and(|m| m >= 89) {
        println!("cargo:rustc-cfg=vsa_avx512");
    }
}
