//! Builds the C anchors of the batched kernels' benchmark (`anchor/pendulum.c`,
//! `anchor/cartpole.c`, `anchor/robot.c`), only with the `c-anchor` feature; without it
//! there is nothing to build.

fn main() {
    #[cfg(feature = "c-anchor")]
    c_anchor();
}

/// Each anchor twice: the Rust kernel's own arithmetic (no fused operations: its returns
/// are the Rust kernel's bit for bit) and the platform's vector math library (libmvec).
#[cfg(feature = "c-anchor")]
fn c_anchor() {
    println!("cargo:rerun-if-changed=anchor/polymath.h");
    for kernel in ["pendulum", "cartpole", "robot"] {
        let file = format!("anchor/{kernel}.c");
        println!("cargo:rerun-if-changed={file}");
        cc::Build::new()
            .file(&file)
            .opt_level(3)
            .flag("-march=native")
            .flag("-ffp-contract=off")
            .flag("-fno-fast-math")
            .compile(&format!("{kernel}_same_math"));
        cc::Build::new()
            .file(&file)
            .opt_level(3)
            .flag("-march=native")
            .flag("-ffast-math")
            .flag("-fopenmp-simd")
            .define("ANCHOR_LIBM", None)
            .compile(&format!("{kernel}_libm"));
    }
    println!("cargo:rustc-link-lib=mvec");
    println!("cargo:rustc-link-lib=m");
}
