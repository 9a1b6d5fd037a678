//! Small matrix helpers shared by the layers (all single-threaded, f32).

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatMut, MatRef, Par};

/// Makes `m` an `[rows, cols]` matrix, reallocating (zero-filled) only if the shape changed.
/// Contents are unspecified afterwards unless a reallocation happened.
pub fn ensure_shape(m: &mut Mat<f32>, rows: usize, cols: usize) {
    if m.nrows() != rows || m.ncols() != cols {
        *m = Mat::zeros(rows, cols);
    }
}

/// `dst = a · b` (or `dst += a · b` with `accumulate`), single-threaded.
pub fn mm(dst: MatMut<'_, f32>, accumulate: bool, a: MatRef<'_, f32>, b: MatRef<'_, f32>) {
    let beta = if accumulate {
        Accum::Add
    } else {
        Accum::Replace
    };
    matmul(dst, beta, a, b, 1.0f32, Par::Seq);
}

/// Adds the bias column `bias` (`[out, 1]`) to every row of `y` (`[B, out]`).
pub fn add_row_bias(y: &mut Mat<f32>, bias: &Mat<f32>) {
    let b = bias.col_as_slice(0);
    for (j, &bj) in b[..y.ncols()].iter().enumerate() {
        let c = y.col_as_slice_mut(j);
        super::fastmath::dispatch(|| c.iter_mut().for_each(|v| *v += bj));
    }
}

/// `acc[j] += Σ_rows g[r, j]` for an `[out, 1]` accumulator.
pub fn add_col_sums(acc: &mut Mat<f32>, g: MatRef<'_, f32>) {
    let out = acc.col_as_slice_mut(0);
    for (j, o) in out.iter_mut().enumerate().take(g.ncols()) {
        let c = col(g, j);
        *o += super::fastmath::dispatch(|| sum_slice(c));
    }
}

/// Sum of a slice with 8 independent accumulators (vectorises; f32).
pub fn sum_slice(x: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let chunks = x.chunks_exact(8);
    let rem = chunks.remainder();
    for c in chunks {
        for k in 0..8 {
            acc[k] += c[k];
        }
    }
    acc.iter().sum::<f32>() + rem.iter().sum::<f32>()
}

/// Column `j` of a column-major view as a slice (views built from a `Mat` by `subrows` /
/// `subcols` are always column-major with unit row stride).
pub fn col<'a>(m: MatRef<'a, f32>, j: usize) -> &'a [f32] {
    m.col(j)
        .try_as_col_major()
        .expect("column-major view")
        .as_slice()
}

/// Mutable column `j` of a column-major view.
pub fn col_mut<'a>(m: MatMut<'a, f32>, j: usize) -> &'a mut [f32] {
    m.col_mut(j)
        .try_as_col_major_mut()
        .expect("column-major view")
        .as_slice_mut()
}

/// Builds a `[rows, cols]` matrix from a row-major slice.
pub fn from_row_major(rows: usize, cols: usize, data: &[f32]) -> Mat<f32> {
    assert_eq!(data.len(), rows * cols, "from_row_major: length mismatch");
    Mat::from_fn(rows, cols, |i, j| data[i * cols + j])
}

/// Row `i` of `m` copied into a `Vec`.
pub fn row_to_vec(m: MatRef<'_, f32>, i: usize) -> Vec<f32> {
    (0..m.ncols()).map(|j| m[(i, j)]).collect()
}
