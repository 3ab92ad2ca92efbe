//! Dense linear algebra of the full-covariance methods (CMA-ES, EPHE with a full
//! covariance): which library factors an n x n matrix, decided once by its size, and the
//! tiled mirroring and symmetry check of a stored matrix.
//!
//! Below [`FAER_FROM`] dimensions nalgebra's routines, which keep the results of earlier
//! versions bit for bit; from [`FAER_FROM`] on faer's, in one thread (`Par::Seq`), which are
//! several times faster there (a 256 x 256 Cholesky factorisation or symmetric
//! eigendecomposition, see docs/PERFORMANCE.md). faer chooses its SIMD kernels at run time,
//! so its bits are the same on one machine whatever the threads of a run, but may differ on
//! a CPU with other vector instructions.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::{cholesky_in_place, cholesky_in_place_scratch};
use faer::{MatMut, Par};
use nalgebra::DMatrix;

/// From this dimension on, faer factors and decomposes (and CMA-ES's products run as
/// faer's matrix products); below it nalgebra and fixed-order loops.
pub const FAER_FROM: usize = 64;

/// The lower Cholesky factor L (row-major, zeros above the diagonal) of the symmetric
/// n x n matrix `m`, or None if it is not positive definite.
pub(crate) fn cholesky_lower(m: &[f64], n: usize) -> Option<Vec<f64>> {
    let mut out = Vec::new();
    cholesky_lower_into(m, n, &mut out).then_some(out)
}

/// [`cholesky_lower`] into `out` (resized to n x n, its allocation reused): true when `m`
/// is positive definite; otherwise `out` holds no factor.
pub(crate) fn cholesky_lower_into(m: &[f64], n: usize, out: &mut Vec<f64>) -> bool {
    out.clear();
    if n < FAER_FROM {
        return nalgebra_lower_into(DMatrix::from_row_slice(n, n, m), out);
    }
    out.extend_from_slice(m);
    faer_lower_in_place(out, n)
}

/// [`cholesky_lower_into`] of `m + rho I`, the shifted matrix formed in `out` itself and
/// factored there: a ridge search's attempt copies `m` once, and keeps no shifted matrix
/// it may not need (the same values, and so the same factor, as shifting a copy first).
pub(crate) fn cholesky_lower_shifted_into(
    m: &[f64],
    n: usize,
    rho: f64,
    out: &mut Vec<f64>,
) -> bool {
    out.clear();
    if n < FAER_FROM {
        let mut a = DMatrix::from_row_slice(n, n, m);
        for i in 0..n {
            a[(i, i)] += rho;
        }
        return nalgebra_lower_into(a, out);
    }
    out.extend_from_slice(m);
    for i in 0..n {
        out[i * n + i] += rho;
    }
    faer_lower_in_place(out, n)
}

/// nalgebra's lower Cholesky factor of the symmetric `a` into `out` (row-major, zeros
/// above the diagonal): true when `a` is positive definite.
fn nalgebra_lower_into(a: DMatrix<f64>, out: &mut Vec<f64>) -> bool {
    let n = a.nrows();
    let Some(l) = a.cholesky().map(|c| c.l()) else {
        return false;
    };
    out.resize(n * n, 0.0);
    for i in 0..n {
        for j in 0..=i {
            out[i * n + j] = l[(i, j)];
        }
    }
    true
}

/// faer's factor of the symmetric n x n matrix in `out`, in place (its column-major form
/// is itself), turned into the row-major lower factor (L_ij, i >= j, is at [j n + i]
/// column-major): true when it is positive definite.
fn faer_lower_in_place(out: &mut [f64], n: usize) -> bool {
    if !faer_cholesky_in_place(out, n) {
        return false;
    }
    lower_to_row_major(out, n);
    true
}

/// faer's in-place factor (L_ij, i >= j, at [j n + i], column-major; the matrix's values
/// above) into the row-major lower factor with zeros above the diagonal.
fn lower_to_row_major(out: &mut [f64], n: usize) {
    for j in 0..n {
        for i in j + 1..n {
            out[i * n + j] = out[j * n + i];
            out[j * n + i] = 0.0;
        }
    }
}

/// Whether the symmetric n x n matrix `m` is positive definite (its Cholesky factorisation
/// succeeds).
pub(crate) fn positive_definite(m: &[f64], n: usize) -> bool {
    if n < FAER_FROM {
        DMatrix::from_column_slice(n, n, m).cholesky().is_some()
    } else {
        faer_cholesky_in_place(&mut m.to_vec(), n)
    }
}

/// faer's Cholesky factorisation, in place, of the symmetric n x n `a` (column-major, the
/// same as row-major for a symmetric matrix): true with the factor in its lower triangle
/// (the upper one keeps the matrix's values), false for a non-positive pivot.
fn faer_cholesky_in_place(a: &mut [f64], n: usize) -> bool {
    let par = Par::Seq;
    let mut scratch = MemBuffer::new(cholesky_in_place_scratch::<f64>(n, par, Default::default()));
    cholesky_in_place(
        MatMut::from_column_major_slice_mut(a, n, n),
        Default::default(),
        par,
        MemStack::new(&mut scratch),
        Default::default(),
    )
    .is_ok()
}

/// The eigenvalues and the eigenvectors (as columns of an n x n column-major matrix) of
/// the symmetric n x n matrix `c`: nalgebra's solver below [`FAER_FROM`] dimensions, faer's
/// from it on (nalgebra's if faer's does not converge).
pub(crate) fn symmetric_eigen(c: &[f64], n: usize) -> (Vec<f64>, Vec<f64>) {
    if n >= FAER_FROM
        && let Some(faer) = faer_eigen(n, c)
    {
        return faer;
    }
    let eig = DMatrix::from_column_slice(n, n, c).symmetric_eigen();
    (
        eig.eigenvalues.as_slice().to_vec(),
        eig.eigenvectors.as_slice().to_vec(),
    )
}

/// The eigenvalues and the eigenvectors (as columns, column-major) of the symmetric n x n
/// matrix `c` by faer, in one thread; None if it does not converge (then nalgebra's solver
/// decomposes it).
fn faer_eigen(n: usize, c: &[f64]) -> Option<(Vec<f64>, Vec<f64>)> {
    use faer::linalg::evd::{ComputeEigenvectors, self_adjoint_evd, self_adjoint_evd_scratch};
    let a = faer::MatRef::from_column_major_slice(c, n, n);
    let mut values = faer::diag::Diag::<f64>::zeros(n);
    let mut vectors = faer::Mat::<f64>::zeros(n, n);
    let par = faer::Par::Seq;
    let params = Default::default();
    let mut scratch = faer::dyn_stack::MemBuffer::new(self_adjoint_evd_scratch::<f64>(
        n,
        ComputeEigenvectors::Yes,
        par,
        params,
    ));
    self_adjoint_evd(
        a,
        values.as_mut(),
        Some(vectors.as_mut()),
        par,
        faer::dyn_stack::MemStack::new(&mut scratch),
        params,
    )
    .ok()?;
    let eigenvalues = (0..n).map(|i| values[i]).collect();
    let basis = (0..n)
        .flat_map(|j| (0..n).map(move |i| (i, j)))
        .map(|(i, j)| vectors[(i, j)])
        .collect();
    Some((eigenvalues, basis))
}

/// Side of the square tiles in which [`mirror`] and [`is_symmetric`] walk a matrix, so
/// that the strided side of each copy or comparison stays within a few cache lines.
const TILE: usize = 16;

/// Calls `visit(i, j)` for every pair j < i of the n x n matrix, tile by tile; stops
/// early, returning false, when `visit` does.
fn strict_lower(n: usize, mut visit: impl FnMut(usize, usize) -> bool) -> bool {
    for bi in (0..n).step_by(TILE) {
        for bj in (0..=bi).step_by(TILE) {
            for i in bi..(bi + TILE).min(n) {
                for j in bj..(bj + TILE).min(i) {
                    if !visit(i, j) {
                        return false;
                    }
                }
            }
        }
    }
    true
}

/// Copies the n x n matrix's triangle c[j n + i], i > j, onto c[i n + j] (in column-major
/// terms the lower triangle onto the upper): the matrix is then exactly symmetric.
pub(crate) fn mirror(c: &mut [f64], n: usize) {
    strict_lower(n, |i, j| {
        c[i * n + j] = c[j * n + i];
        true
    });
}

/// The other direction of [`mirror`]: c[i n + j], i > j (row i's entries before the
/// diagonal, the loops' triangle), onto c[j n + i].
pub(crate) fn mirror_rows(c: &mut [f64], n: usize) {
    strict_lower(n, |i, j| {
        c[j * n + i] = c[i * n + j];
        true
    });
}

/// Whether the n x n matrix is exactly symmetric.
pub(crate) fn is_symmetric(c: &[f64], n: usize) -> bool {
    strict_lower(n, |i, j| c[i * n + j] == c[j * n + i])
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A A' / n + I for a fixed A: symmetric positive definite.
    pub(crate) fn spd(n: usize) -> Vec<f64> {
        let a: Vec<f64> = (0..n * n)
            .map(|k| ((k * 7919) % 101) as f64 / 50.0 - 1.0)
            .collect();
        let mut m = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..n {
                let dot: f64 = (0..n).map(|k| a[i * n + k] * a[j * n + k]).sum();
                m[i * n + j] = dot / n as f64 + if i == j { 1.0 } else { 0.0 };
            }
        }
        m
    }

    #[test]
    fn a_shifted_factor_is_that_of_the_shifted_copy() {
        // Both libraries' sides of FAER_FROM, bit for bit; and a shift that leaves the
        // matrix indefinite is refused.
        for n in [7, FAER_FROM + 6] {
            let m = spd(n);
            for rho in [0.0, 1e-9, 0.3] {
                let mut shifted = m.clone();
                for i in 0..n {
                    shifted[i * n + i] += rho;
                }
                let mut out = vec![1.0; 3];
                assert!(cholesky_lower_shifted_into(&m, n, rho, &mut out));
                assert_eq!(Some(out), cholesky_lower(&shifted, n), "n {n}, rho {rho}");
            }
            let mut out = Vec::new();
            assert!(!cholesky_lower_shifted_into(&m, n, -1e6, &mut out));
        }
    }

    #[test]
    fn both_libraries_factor_and_refuse_alike() {
        // By hand: [[4, 2], [2, 3]] = L L' with L = [[2, 0], [1, sqrt 2]].
        let l = cholesky_lower(&[4.0, 2.0, 2.0, 3.0], 2).unwrap();
        assert_eq!(l[..3], [2.0, 0.0, 1.0]);
        assert!((l[3] - 2f64.sqrt()).abs() < 1e-15);
        for n in [FAER_FROM - 1, FAER_FROM, 100] {
            let m = spd(n);
            let l = cholesky_lower(&m, n).unwrap();
            // L L' = m to rounding, L lower triangular.
            let worst = (0..n)
                .flat_map(|i| (0..n).map(move |j| (i, j)))
                .map(|(i, j)| {
                    let v: f64 = (0..n).map(|k| l[i * n + k] * l[j * n + k]).sum();
                    (v - m[i * n + j]).abs()
                })
                .fold(0.0, f64::max);
            assert!(worst < 1e-12, "n = {n}: {worst}");
            assert!((0..n).all(|i| (i + 1..n).all(|j| l[i * n + j] == 0.0)));
            assert!(positive_definite(&m, n));
            // An indefinite matrix: one diagonal entry made negative.
            let mut bad = m.clone();
            bad[n * n - 1] = -1.0;
            assert!(cholesky_lower(&bad, n).is_none(), "n = {n}");
            assert!(!positive_definite(&bad, n), "n = {n}");
        }
    }

    #[test]
    fn the_tiles_cover_every_pair_once() {
        for n in [0, 1, 5, 16, 17, 40] {
            let mut pairs = Vec::new();
            strict_lower(n, |i, j| {
                pairs.push((i, j));
                true
            });
            pairs.sort();
            let all: Vec<(usize, usize)> =
                (0..n).flat_map(|i| (0..i).map(move |j| (i, j))).collect();
            assert_eq!(pairs, all, "n = {n}");
            let mut c: Vec<f64> = (0..n * n).map(|v| v as f64).collect();
            assert_eq!(is_symmetric(&c, n), n < 2);
            mirror(&mut c, n);
            assert!(is_symmetric(&c, n));
            // Column-major lower (i > j at c[j n + i]) kept, upper overwritten from it.
            assert!((0..n).all(|j| (j..n).all(|i| c[j * n + i] == (j * n + i) as f64)));
            let mut c: Vec<f64> = (0..n * n).map(|v| v as f64).collect();
            mirror_rows(&mut c, n);
            assert!(is_symmetric(&c, n));
            assert!((0..n).all(|i| (0..=i).all(|j| c[i * n + j] == (i * n + j) as f64)));
        }
    }
}
