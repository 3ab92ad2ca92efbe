//! Builds the C anchor of the batched pendulum's benchmark (`anchor/pendulum.c`), only with
//! the `c-anchor` feature; without it there is nothing to build.

fn main() {
    #[cfg(feature = "c-anchor")]
    c_anchor();
}

/// The anchor twice: the Rust kernel's own arithmetic (no fused operations: its returns
/// are the Rust kernel's bit for bit) and the platform's vector math library (libmvec).
#[cfg(feature = "c-anchor")]
fn c_anchor() {
    println!("cargo:rerun-if-changed=anchor/pendulum.c");
    cc::Build::new()
        .file("anchor/pendulum.c")
        .opt_level(3)
        .flag("-march=native")
        .flag("-ffp-contract=off")
        .flag("-fno-fast-math")
        .compile("pendulum_same_math");
    cc::Build::new()
        .file("anchor/pendulum.c")
        .opt_level(3)
        .flag("-march=native")
        .flag("-ffast-math")
        .flag("-fopenmp-simd")
        .define("ANCHOR_LIBM", None)
        .compile("pendulum_libm");
    println!("cargo:rustc-link-lib=mvec");
    println!("cargo:rustc-link-lib=m");
}
