//! Dense f32 matrix products through gemm's f32 kernels (`gemm-f32`, what candle itself calls), with
//! transposed operands read in place through strides instead of copied: the backward passes of
//! training. Their order of summation depends on the CPU's kernels; the forward pass, which
//! planning runs, uses `forward_matmul.rs` instead (the same bits on every CPU).

/// A row-major matrix operand: `rows × cols` stored as given, or, with `transposed`, the
/// transpose of a stored row-major `cols × rows` matrix.
#[derive(Clone, Copy)]
pub(crate) struct Operand<'a> {
    data: &'a [f32],
    transposed: bool,
}

impl<'a> Operand<'a> {
    /// The matrix as stored.
    pub(crate) fn plain(data: &'a [f32]) -> Self {
        Self { data, transposed: false }
    }

    /// The transpose of the stored matrix.
    pub(crate) fn transposed(data: &'a [f32]) -> Self {
        Self { data, transposed: true }
    }

    /// The values as stored.
    pub(crate) fn data(&self) -> &'a [f32] {
        self.data
    }

    /// (row stride, column stride) of the logical `rows × cols` matrix, in values.
    pub(crate) fn strides_of(&self, rows: usize, cols: usize) -> (usize, usize) {
        if self.transposed { (1, rows) } else { (cols, 1) }
    }
}

/// Checks the shapes of `dst = a · b` (panics if a slice is too short) and does the products
/// that need no multiplication: none with `m` or `n` zero, and with `k` zero `dst` stays (or
/// becomes 0 without `accumulate`). True when that was all.
pub(crate) fn done_without_products(dst: &mut [f32], m: usize, n: usize, k: usize, a: Operand, b: Operand, accumulate: bool) -> bool {
    assert!(dst.len() >= m * n && a.data.len() >= m * k && b.data.len() >= k * n, "matmul shapes");
    if k == 0 && !accumulate {
        dst[..m * n].fill(0.0);
    }
    m == 0 || n == 0 || k == 0
}

/// `dst (m × n, row-major) = a (m × k) · b (k × n)`, or `dst += a · b` with `accumulate`.
///
/// On the calling thread: the network splits batches over threads itself (`parallel.rs`).
pub(crate) fn matmul(dst: &mut [f32], m: usize, n: usize, k: usize, a: Operand, b: Operand, accumulate: bool) {
    if done_without_products(dst, m, n, k, a, b, accumulate) {
        return;
    }
    let (a_rs, a_cs) = a.strides_of(m, k);
    let (b_rs, b_cs) = b.strides_of(k, n);
    let [a_rs, a_cs, b_rs, b_cs] = [a_rs, a_cs, b_rs, b_cs].map(|s| s as isize);
    let (dst_cs, dst_rs) = (1, n as isize);
    let gemm = gemm_f32::gemm::f32::get_gemm_fn();
    let none = gemm_common::Parallelism::None;
    // SAFETY: the asserts above bound every index the strides reach: a logical (i, j) of an
    // m × k operand lies at i·rs + j·cs < m·k for both layouts, likewise for b and dst.
    unsafe {
        // As the `gemm` crate's entry point does: its kernels prefer a column-major destination,
        // so a row-major one is computed as the transpose, dstᵀ = bᵀ·aᵀ. Every stride here is
        // positive, the one other case that entry point rewrites.
        if dst_cs < dst_rs {
            #[rustfmt::skip]
            gemm(n, m, k, dst.as_mut_ptr(), dst_rs, dst_cs, accumulate, b.data.as_ptr(), b_rs, b_cs, a.data.as_ptr(), a_rs, a_cs, 1.0, 1.0, false, false, false, none);
        } else {
            #[rustfmt::skip]
            gemm(m, n, k, dst.as_mut_ptr(), dst_cs, dst_rs, accumulate, a.data.as_ptr(), a_cs, a_rs, b.data.as_ptr(), b_cs, b_rs, 1.0, 1.0, false, false, false, none);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(a: &[f32], b: &[f32], m: usize, n: usize, k: usize) -> Vec<f32> {
        (0..m * n)
            .map(|ij| (0..k).map(|l| a[ij / n * k + l] * b[l * n + ij % n]).sum())
            .collect()
    }

    fn transpose(x: &[f32], rows: usize, cols: usize) -> Vec<f32> {
        (0..rows * cols).map(|ji| x[ji % rows * cols + ji / rows]).collect()
    }

    /// Every combination of transposed operands and accumulation against the triple loop.
    #[test]
    fn products_match_the_triple_loop() {
        let (m, n, k) = (7, 5, 3);
        let a: Vec<f32> = (0..m * k).map(|i| (i as f32 * 0.37).sin()).collect();
        let b: Vec<f32> = (0..k * n).map(|i| (i as f32 * 0.71).cos()).collect();
        let want = naive(&a, &b, m, n, k);
        let (at, bt) = (transpose(&a, m, k), transpose(&b, k, n));
        for (ao, bo) in [
            (Operand::plain(&a), Operand::plain(&b)),
            (Operand::transposed(&at), Operand::plain(&b)),
            (Operand::plain(&a), Operand::transposed(&bt)),
            (Operand::transposed(&at), Operand::transposed(&bt)),
        ] {
            let mut dst = vec![1.0; m * n];
            matmul(&mut dst, m, n, k, ao, bo, false);
            assert!(dst.iter().zip(&want).all(|(x, y)| (x - y).abs() < 1e-5));
            matmul(&mut dst, m, n, k, ao, bo, true);
            assert!(dst.iter().zip(&want).all(|(x, y)| (x - 2.0 * y).abs() < 1e-5));
        }
    }

    /// The same bits as the `gemm` crate's entry point (which training called before it was
    /// replaced by its f32 kernels), for row and column vectors too.
    #[test]
    fn products_are_the_gemm_crates_bits() {
        for (m, n, k) in [(33, 17, 29), (1, 40, 64), (40, 1, 64), (64, 64, 1), (128, 96, 200)] {
            let a: Vec<f32> = (0..m * k).map(|i| (i as f32 * 0.37).sin()).collect();
            let b: Vec<f32> = (0..k * n).map(|i| (i as f32 * 0.71).cos()).collect();
            let (at, bt) = (transpose(&a, m, k), transpose(&b, k, n));
            for (ao, bo) in [(Operand::plain(&a), Operand::plain(&b)), (Operand::transposed(&at), Operand::transposed(&bt))] {
                let mut ours = vec![0.5; m * n];
                matmul(&mut ours, m, n, k, ao, bo, true);
                let mut theirs = vec![0.5; m * n];
                let (a_rs, a_cs) = ao.strides_of(m, k);
                let (b_rs, b_cs) = bo.strides_of(k, n);
                // SAFETY: the same shapes and strides as `matmul`'s call.
                unsafe {
                    #[rustfmt::skip]
                    gemm::gemm(m, n, k, theirs.as_mut_ptr(), 1, n as isize, true, ao.data().as_ptr(), a_cs as isize, a_rs as isize, bo.data().as_ptr(), b_cs as isize, b_rs as isize, 1.0f32, 1.0, false, false, false, gemm::Parallelism::None);
                }
                assert!(ours.iter().zip(&theirs).all(|(x, y)| x.to_bits() == y.to_bits()), "{m}×{n}×{k}");
            }
        }
    }
}
