//! The forward pass's matrix products, by default in one fixed arithmetic order, so that a
//! planned path is the same bytes on every CPU and at every thread count.
//!
//! Why: the rollout is autoregressive, so a last-bit difference in one denoiser call becomes
//! another path a few chunks later. `gemm` picks other micro-kernels on AVX2 and AVX-512 CPUs,
//! and with them another order of the sums (issue 23: the CI suite's shelves case planned 2834
//! poses on one CPU and 2837 on another).
//!
//! In the fixed order every output element is one chain of fused multiply-adds over `k` in
//! increasing order, `acc ← fma(a[i][l], b[l][j], acc)`, starting from the destination
//! (`accumulate`) or zero. A kernel only chooses how many such chains run side by side in SIMD
//! lanes, which cannot change a bit: every fixed-order kernel gives the portable one's output,
//! on any CPU (IEEE 754 fixes the result of a fused multiply-add). Tiles never split `k`, and
//! padding lanes are dropped, so an element does not depend on `m`, `n` or where it falls in a
//! tile: a batch row's output is the same whichever rows share its call.

use std::sync::atomic::{AtomicU8, Ordering};

use super::matmul::{Operand, done_without_products, matmul};

/// Columns of a full tile.
const NR: usize = 6;

/// A tile of the output, column by column: `R` rows (two registers of the kernel), `C` columns.
type Tile<const R: usize, const C: usize> = [[f32; R]; C];

/// The environment variable that selects the kernel: `auto` (the default: the fastest
/// fixed-order kernel this CPU runs), `portable`, `avx2`, `avx512` or `gemm`. The fixed-order
/// kernels give the same bits; the variable exists so that one machine can check them all
/// (`tests/reproducible_policy.rs`), and so that `gemm` can be measured against them.
pub const KERNEL_ENV: &str = "COVSIM_MATMUL_KERNEL";

/// How the forward pass multiplies matrices.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum MatmulKernel {
    /// The fixed order in plain Rust with `libm`'s correctly rounded `fmaf`: any CPU, slowly
    /// (a software FMA, as a CPU without FMA instructions needs).
    Portable = 1,
    /// The fixed order in AVX2 registers with FMA instructions, 16 × 6 outputs at a time.
    Avx2Fma = 2,
    /// The fixed order in AVX-512 registers, 32 × 6 outputs at a time.
    Avx512 = 4,
    /// The `gemm` crate's fastest kernels for this CPU (what training's backward uses). Not
    /// reproducible: its order of summation, and with it a planned path, depends on the CPU.
    Gemm = 3,
}

/// A kernel that cannot be used, from [`KERNEL_ENV`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum KernelError {
    /// Not a kernel's name.
    #[error("{KERNEL_ENV}={value}: not a kernel; use auto, portable, avx2, avx512 or gemm")]
    Unknown {
        /// What the variable held.
        value: String,
    },
    /// This CPU cannot run it.
    #[error("{KERNEL_ENV}={value}: this CPU has no {missing}; use auto or portable")]
    Unsupported {
        /// What the variable held.
        value: String,
        /// The instruction sets it lacks.
        missing: &'static str,
    },
}

/// The process's kernel as its `u8`; 0 until first read.
static SELECTED: AtomicU8 = AtomicU8::new(0);

impl MatmulKernel {
    /// Every kernel.
    pub const ALL: [Self; 4] = [Self::Portable, Self::Avx2Fma, Self::Avx512, Self::Gemm];

    /// The name [`KERNEL_ENV`] takes.
    pub fn name(self) -> &'static str {
        match self {
            Self::Portable => "portable",
            Self::Avx2Fma => "avx2",
            Self::Avx512 => "avx512",
            Self::Gemm => "gemm",
        }
    }

    /// Whether its output is the fixed order's (the same bits on every CPU).
    pub fn is_reproducible(self) -> bool {
        self != Self::Gemm
    }

    /// Whether this CPU runs it.
    pub fn is_supported(self) -> bool {
        match self {
            Self::Portable | Self::Gemm => true,
            #[cfg(target_arch = "x86_64")]
            Self::Avx2Fma => is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma"),
            #[cfg(target_arch = "x86_64")]
            Self::Avx512 => is_x86_feature_detected!("avx512f"),
            #[cfg(not(target_arch = "x86_64"))]
            Self::Avx2Fma | Self::Avx512 => false,
        }
    }

    /// What this CPU would need to run it.
    fn needs(self) -> &'static str {
        match self {
            Self::Avx2Fma => "AVX2 and FMA",
            Self::Avx512 => "AVX-512F",
            Self::Portable | Self::Gemm => "nothing",
        }
    }

    /// The fastest fixed-order kernel this CPU runs.
    pub fn fastest() -> Self {
        [Self::Avx512, Self::Avx2Fma].into_iter().find(|k| k.is_supported()).unwrap_or(Self::Portable)
    }

    /// The kernel `value` names (`auto` or empty: [`Self::fastest`]), if this CPU runs it.
    pub fn from_name(value: &str) -> Result<Self, KernelError> {
        let kernel = match value.trim() {
            "" | "auto" => return Ok(Self::fastest()),
            name => Self::ALL
                .into_iter()
                .find(|k| k.name() == name)
                .ok_or_else(|| KernelError::Unknown { value: value.to_string() })?,
        };
        if !kernel.is_supported() {
            return Err(KernelError::Unsupported {
                value: value.to_string(),
                missing: kernel.needs(),
            });
        }
        Ok(kernel)
    }

    /// The kernel [`KERNEL_ENV`] asks for ([`Self::fastest`] when it is unset).
    pub fn from_env() -> Result<Self, KernelError> {
        match std::env::var(KERNEL_ENV) {
            Ok(value) => Self::from_name(&value),
            Err(_) => Ok(Self::fastest()),
        }
    }

    /// The process's kernel: the last [`Self::select`], else [`Self::from_env`] read once. A
    /// value it refuses falls back to [`Self::fastest`]; the CLI refuses such a value at
    /// start-up with the error, so nobody is misled about what ran.
    pub fn selected() -> Self {
        match SELECTED.load(Ordering::Relaxed) {
            1 => Self::Portable,
            2 => Self::Avx2Fma,
            3 => Self::Gemm,
            4 => Self::Avx512,
            _ => {
                let kernel = Self::from_env().unwrap_or_else(|_| Self::fastest());
                SELECTED.store(kernel as u8, Ordering::Relaxed);
                kernel
            }
        }
    }

    /// Makes this the kernel of every later forward pass in the process (the policy bench
    /// switches between rounds). Panics if this CPU cannot run it.
    pub fn select(self) {
        assert!(self.is_supported(), "the {} kernel on a CPU without it", self.name());
        SELECTED.store(self as u8, Ordering::Relaxed);
    }
}

/// `dst (m × n, row-major) = a (m × k) · b (k × n)`, or `dst += a · b` with `accumulate`, with
/// the process's kernel ([`MatmulKernel::selected`]).
pub(crate) fn forward_matmul(dst: &mut [f32], m: usize, n: usize, k: usize, a: Operand, b: Operand, accumulate: bool) {
    match MatmulKernel::selected() {
        MatmulKernel::Gemm => matmul(dst, m, n, k, a, b, accumulate),
        kernel => ordered_matmul(kernel, dst, m, n, k, a, b, accumulate),
    }
}

/// The product in the fixed order of the module documentation, on a fixed-order kernel that
/// this CPU runs (panics otherwise).
#[allow(clippy::too_many_arguments)]
pub(crate) fn ordered_matmul(
    kernel: MatmulKernel,
    dst: &mut [f32],
    m: usize,
    n: usize,
    k: usize,
    a: Operand,
    b: Operand,
    accumulate: bool,
) {
    assert!(kernel.is_supported() && kernel.is_reproducible(), "the fixed order on {}", kernel.name());
    // An empty chain (k = 0) leaves its start.
    if done_without_products(dst, m, n, k, a, b, accumulate) {
        return;
    }
    let product = Product { dst, m, n, k, a, b, accumulate };
    match kernel {
        MatmulKernel::Avx512 => product.tiled::<32>(kernel),
        _ => product.tiled::<16>(kernel),
    }
}

/// One call's operands.
struct Product<'a, 'd> {
    dst: &'d mut [f32],
    m: usize,
    n: usize,
    k: usize,
    a: Operand<'a>,
    b: Operand<'a>,
    accumulate: bool,
}

impl Product<'_, '_> {
    /// Tiles of `R` rows × [`NR`] columns: the rows of A are packed into panels [tile][l][R] (the
    /// activations, m × k values, once per call), B is read in place, one value broadcast per
    /// column and step (B is the weight: packing it would cost its whole size on every call of a
    /// batch-1 planner). Leftover columns go one at a time; padded rows are dropped.
    fn tiled<const R: usize>(self, kernel: MatmulKernel) {
        let Self { dst, m, n, k, a, b, accumulate } = self;
        let row_tiles = m.div_ceil(R);
        let mut a_panels = vec![0.0f32; row_tiles * k * R];
        let (a_rs, a_cs) = a.strides_of(m, k);
        for i in 0..m {
            let panel = &mut a_panels[(i / R) * k * R..];
            for l in 0..k {
                panel[l * R + i % R] = a.data()[i * a_rs + l * a_cs];
            }
        }
        let (b_rs, b_cs) = b.strides_of(k, n);
        let b = Columns { data: b.data(), k, rs: b_rs, cs: b_cs };
        for t in 0..row_tiles {
            let a_panel = &a_panels[t * k * R..(t + 1) * k * R];
            let rows = (t * R, R.min(m - t * R));
            let mut j0 = 0;
            while j0 < n {
                if n - j0 >= NR {
                    run_tile::<R, NR>(kernel, dst, n, rows, j0, a_panel, &b, accumulate);
                    j0 += NR;
                } else {
                    run_tile::<R, 1>(kernel, dst, n, rows, j0, a_panel, &b, accumulate);
                    j0 += 1;
                }
            }
        }
    }
}

/// B read in place: element (l, j) at `l·rs + j·cs`, l < k.
struct Columns<'a> {
    data: &'a [f32],
    k: usize,
    rs: usize,
    cs: usize,
}

impl Columns<'_> {
    /// Column j's first value and stride (bounds checked once per column for all k values).
    fn column(&self, j: usize) -> (*const f32, usize) {
        assert!(self.k > 0 && j * self.cs + (self.k - 1) * self.rs < self.data.len(), "column {j} of B");
        // SAFETY: in bounds by the assert.
        (unsafe { self.data.as_ptr().add(j * self.cs) }, self.rs)
    }
}

/// Columns `j0 … j0 + C` of the row tile `(i0, rows)`: loaded from `dst` (or zero), advanced
/// over every l, stored back without the padding rows.
#[allow(clippy::too_many_arguments)]
fn run_tile<const R: usize, const C: usize>(
    kernel: MatmulKernel,
    dst: &mut [f32],
    n: usize,
    (i0, rows): (usize, usize),
    j0: usize,
    a_panel: &[f32],
    b: &Columns,
    accumulate: bool,
) {
    let mut tile: Tile<R, C> = [[0.0; R]; C];
    if accumulate {
        for (c, column) in tile.iter_mut().enumerate() {
            for r in 0..rows {
                column[r] = dst[(i0 + r) * n + j0 + c];
            }
        }
    }
    let columns: [(*const f32, usize); C] = std::array::from_fn(|c| b.column(j0 + c));
    // SAFETY (all arms): `ordered_matmul` checked that this CPU runs the kernel; every column
    // holds k values at its stride (`Columns::column`) and the panel k × R.
    match kernel {
        #[cfg(target_arch = "x86_64")]
        MatmulKernel::Avx2Fma => unsafe { tile_avx2_fma(&mut tile, a_panel, &columns) },
        #[cfg(target_arch = "x86_64")]
        MatmulKernel::Avx512 => unsafe { tile_avx512(&mut tile, a_panel, &columns) },
        _ => unsafe { tile_portable(&mut tile, a_panel, &columns) },
    }
    for (c, column) in tile.iter().enumerate() {
        for r in 0..rows {
            dst[(i0 + r) * n + j0 + c] = column[r];
        }
    }
}

/// One tile, element by element (`libm`'s correctly rounded `fmaf`, as on a CPU without FMA).
///
/// # Safety
/// Each column pointer must hold `a_panel.len() / R` values at its stride.
unsafe fn tile_portable<const R: usize, const C: usize>(tile: &mut Tile<R, C>, a_panel: &[f32], columns: &[(*const f32, usize); C]) {
    for (l, a) in a_panel.chunks_exact(R).enumerate() {
        for (column, &(ptr, stride)) in tile.iter_mut().zip(columns) {
            // SAFETY: l < k, within the column by the caller's contract.
            let bv = unsafe { *ptr.add(l * stride) };
            for (t, &ar) in column.iter_mut().zip(a) {
                *t = libm::fmaf(ar, bv, *t);
            }
        }
    }
}

/// One tile of 16 rows in AVX registers: per l, two loads of A's panel, a broadcast of each
/// column's value and 2·C FMAs, lane by lane the chains of [`tile_portable`].
///
/// # Safety
/// The CPU must have AVX2 and FMA; each column pointer must hold `a_panel.len() / 16` values at
/// its stride.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn tile_avx2_fma<const R: usize, const C: usize>(tile: &mut Tile<R, C>, a_panel: &[f32], columns: &[(*const f32, usize); C]) {
    use std::arch::x86_64::{__m256, _mm256_fmadd_ps, _mm256_loadu_ps, _mm256_set1_ps, _mm256_setzero_ps, _mm256_storeu_ps};
    assert_eq!(R, 16, "AVX2 tiles are 16 rows");
    let (k, a) = (a_panel.len() / R, a_panel.as_ptr());
    // SAFETY: the panel holds k × 16 values and every column k values at its stride.
    unsafe {
        let mut acc: [[__m256; 2]; C] = [[_mm256_setzero_ps(); 2]; C];
        for (column, regs) in tile.iter().zip(acc.iter_mut()) {
            regs[0] = _mm256_loadu_ps(column.as_ptr());
            regs[1] = _mm256_loadu_ps(column.as_ptr().add(8));
        }
        for l in 0..k {
            let a0 = _mm256_loadu_ps(a.add(l * R));
            let a1 = _mm256_loadu_ps(a.add(l * R + 8));
            for (regs, &(ptr, stride)) in acc.iter_mut().zip(columns) {
                let bv = _mm256_set1_ps(*ptr.add(l * stride));
                regs[0] = _mm256_fmadd_ps(a0, bv, regs[0]);
                regs[1] = _mm256_fmadd_ps(a1, bv, regs[1]);
            }
        }
        for (column, regs) in tile.iter_mut().zip(acc.iter()) {
            _mm256_storeu_ps(column.as_mut_ptr(), regs[0]);
            _mm256_storeu_ps(column.as_mut_ptr().add(8), regs[1]);
        }
    }
}

/// [`tile_avx2_fma`] with 32 rows in AVX-512 registers.
///
/// # Safety
/// The CPU must have AVX-512F; each column pointer must hold `a_panel.len() / 32` values at its
/// stride.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn tile_avx512<const R: usize, const C: usize>(tile: &mut Tile<R, C>, a_panel: &[f32], columns: &[(*const f32, usize); C]) {
    use std::arch::x86_64::{__m512, _mm512_fmadd_ps, _mm512_loadu_ps, _mm512_set1_ps, _mm512_setzero_ps, _mm512_storeu_ps};
    assert_eq!(R, 32, "AVX-512 tiles are 32 rows");
    let (k, a) = (a_panel.len() / R, a_panel.as_ptr());
    // SAFETY: the panel holds k × 32 values and every column k values at its stride.
    unsafe {
        let mut acc: [[__m512; 2]; C] = [[_mm512_setzero_ps(); 2]; C];
        for (column, regs) in tile.iter().zip(acc.iter_mut()) {
            regs[0] = _mm512_loadu_ps(column.as_ptr());
            regs[1] = _mm512_loadu_ps(column.as_ptr().add(16));
        }
        for l in 0..k {
            let a0 = _mm512_loadu_ps(a.add(l * R));
            let a1 = _mm512_loadu_ps(a.add(l * R + 16));
            for (regs, &(ptr, stride)) in acc.iter_mut().zip(columns) {
                let bv = _mm512_set1_ps(*ptr.add(l * stride));
                regs[0] = _mm512_fmadd_ps(a0, bv, regs[0]);
                regs[1] = _mm512_fmadd_ps(a1, bv, regs[1]);
            }
        }
        for (column, regs) in tile.iter_mut().zip(acc.iter()) {
            _mm512_storeu_ps(column.as_mut_ptr(), regs[0]);
            _mm512_storeu_ps(column.as_mut_ptr().add(16), regs[1]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The module's definition written out: one fma chain per element, l increasing.
    fn chains(a: &[f32], b: &[f32], init: &[f32], m: usize, n: usize, k: usize) -> Vec<f32> {
        (0..m * n)
            .map(|ij| (0..k).fold(init[ij], |acc, l| a[ij / n * k + l].mul_add(b[l * n + ij % n], acc)))
            .collect()
    }

    fn values(len: usize, seed: f32) -> Vec<f32> {
        (0..len).map(|i| ((i as f32 + 1.0) * seed).sin() * 3.0).collect()
    }

    fn transpose(x: &[f32], rows: usize, cols: usize) -> Vec<f32> {
        (0..rows * cols).map(|ji| x[ji % rows * cols + ji / rows]).collect()
    }

    /// Every kernel this CPU runs gives the definition's bits, for shapes with partial tiles,
    /// both operand layouts and with and without accumulation.
    #[test]
    fn every_kernel_gives_the_fixed_order_bits() {
        for &(m, n, k) in &[(1, 1, 1), (3, 5, 7), (4, 16, 3), (9, 33, 70), (17, 64, 640), (70, 13, 9), (2, 7, 0)] {
            let (a, b) = (values(m * k, 0.37), values(k * n, 0.71));
            let init = values(m * n, 0.13);
            let (at, bt) = (transpose(&a, m, k), transpose(&b, k, n));
            for accumulate in [false, true] {
                let start = if accumulate { init.clone() } else { vec![0.0; m * n] };
                let want = chains(&a, &b, &start, m, n, k);
                for kernel in MatmulKernel::ALL.into_iter().filter(|k| k.is_supported() && k.is_reproducible()) {
                    for (ao, bo) in [
                        (Operand::plain(&a), Operand::plain(&b)),
                        (Operand::transposed(&at), Operand::transposed(&bt)),
                    ] {
                        let mut dst = init.clone();
                        ordered_matmul(kernel, &mut dst, m, n, k, ao, bo, accumulate);
                        let same = dst.iter().zip(&want).all(|(x, y)| x.to_bits() == y.to_bits());
                        assert!(same, "{} kernel, {m}×{n}×{k}, accumulate {accumulate}", kernel.name());
                    }
                }
            }
        }
    }

    /// A row's output does not depend on the other rows of its call (batch rows are split over
    /// threads by count).
    #[test]
    fn a_row_does_not_depend_on_its_neighbours() {
        // Rows in three tiles of either size, columns in full and leftover tiles.
        let (m, n, k) = (70, 20, 37);
        let (a, b) = (values(m * k, 0.29), values(k * n, 0.53));
        let kernel = MatmulKernel::fastest();
        let mut all = vec![0.0; m * n];
        ordered_matmul(kernel, &mut all, m, n, k, Operand::plain(&a), Operand::plain(&b), false);
        for i in 0..m {
            let mut one = vec![0.0; n];
            ordered_matmul(kernel, &mut one, 1, n, k, Operand::plain(&a[i * k..(i + 1) * k]), Operand::plain(&b), false);
            assert_eq!(one, all[i * n..(i + 1) * n]);
        }
    }

    #[test]
    fn kernel_names_are_checked() {
        assert_eq!(MatmulKernel::from_name("portable"), Ok(MatmulKernel::Portable));
        assert_eq!(MatmulKernel::from_name("auto"), Ok(MatmulKernel::fastest()));
        let err = MatmulKernel::from_name("avx9").unwrap_err().to_string();
        assert!(err.contains("COVSIM_MATMUL_KERNEL=avx9") && err.contains("portable"), "{err}");
        assert_eq!(MatmulKernel::from_name("gemm"), Ok(MatmulKernel::Gemm));
    }
}
