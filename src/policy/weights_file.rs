//! Weights on disk: named f32 tensors in a safetensors file (`model.safetensors`, training
//! checkpoints, the baselines' weights, the PyTorch replica's batch).
//!
//! Read and written through the `safetensors` crate, which is the format's reference
//! implementation and has no tensor library behind it: the policy's engine keeps its parameters
//! in one flat buffer (`denoiser::ParamLayout`), so all it needs from a file is names, shapes
//! and values.

use std::collections::HashMap;
use std::path::Path;

use safetensors::tensor::{Dtype, SafeTensors, TensorView};

use super::PolicyError;

/// One tensor: its shape and its values in row-major order.
#[derive(Debug, Clone, PartialEq)]
pub struct NamedTensor {
    /// Its shape.
    pub shape: Vec<usize>,
    /// Its values, row-major; as many as the shape's product.
    pub values: Vec<f32>,
}

impl NamedTensor {
    /// A tensor of `shape` holding `values`.
    ///
    /// # Panics
    /// If the shape's product is not the number of values (a caller's bug, not bad input).
    pub fn new(shape: Vec<usize>, values: Vec<f32>) -> Self {
        assert_eq!(shape.iter().product::<usize>(), values.len(), "shape {shape:?} for {} values", values.len());
        Self { shape, values }
    }
}

/// Tensors by name, as a file holds them.
pub type NamedTensors = HashMap<String, NamedTensor>;

/// The tensors of the safetensors file at `path`. F32 tensors are read as they are, F16 and BF16
/// ones exactly and F64 ones rounded to f32; any other type is an error naming the tensor.
pub fn read_weights(path: &Path) -> Result<NamedTensors, PolicyError> {
    let err = |message: String| PolicyError::File {
        path: path.into(),
        message,
    };
    let bytes = std::fs::read(path).map_err(|e| err(e.to_string()))?;
    let file = SafeTensors::deserialize(&bytes).map_err(|e| err(format!("not a safetensors file: {e}")))?;
    file.iter()
        .map(|(name, view)| {
            let data = view.data();
            let values: Vec<f32> = match view.dtype() {
                Dtype::F32 => data.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect(),
                Dtype::F64 => data
                    .chunks_exact(8)
                    .map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes")) as f32)
                    .collect(),
                Dtype::F16 => data.chunks_exact(2).map(|b| f16_to_f32(u16::from_le_bytes([b[0], b[1]]))).collect(),
                Dtype::BF16 => data.chunks_exact(2).map(|b| f32::from_bits(u32::from(u16::from_le_bytes([b[0], b[1]])) << 16)).collect(),
                other => return Err(err(format!("tensor {name} holds {other:?} values; covsim reads F32, F64, F16 or BF16"))),
            };
            Ok((name.to_string(), NamedTensor::new(view.shape().to_vec(), values)))
        })
        .collect()
}

/// An IEEE half-precision value as f32 (exact: every f16 is an f32).
fn f16_to_f32(h: u16) -> f32 {
    let sign = u32::from(h >> 15) << 31;
    let exponent = u32::from((h >> 10) & 0x1f);
    let mantissa = u32::from(h & 0x3ff);
    let bits = match exponent {
        0 if mantissa == 0 => sign,
        // Subnormal: mantissa × 2^-24.
        0 => {
            let magnitude = mantissa as f32 * 2f32.powi(-24);
            return if sign == 0 { magnitude } else { -magnitude };
        }
        0x1f => sign | 0x7f80_0000 | (mantissa << 13),
        _ => sign | ((exponent + 127 - 15) << 23) | (mantissa << 13),
    };
    f32::from_bits(bits)
}

/// Writes `tensors` (as F32) to `path` atomically: a reader sees the old file or the new one,
/// never a part of it.
pub fn write_weights(tensors: &NamedTensors, path: &Path) -> Result<(), PolicyError> {
    let err = |message: String| PolicyError::File {
        path: path.into(),
        message,
    };
    let bytes: HashMap<&str, Vec<u8>> = tensors
        .iter()
        .map(|(name, t)| (name.as_str(), t.values.iter().flat_map(|v| v.to_le_bytes()).collect()))
        .collect();
    let views = tensors
        .iter()
        .map(|(name, t)| {
            TensorView::new(Dtype::F32, t.shape.clone(), &bytes[name.as_str()])
                .map(|view| (name.as_str(), view))
                .map_err(|e| err(format!("tensor {name}: {e}")))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let serialised = safetensors::tensor::serialize(views, None).map_err(|e| err(e.to_string()))?;
    crate::atomic_write::write_atomically(path, |w| w.write_all(&serialised)).map_err(|e| err(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tensors_read_back_as_written() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("w.safetensors");
        let tensors = NamedTensors::from([
            ("a.weight".to_string(), NamedTensor::new(vec![2, 3], vec![1.0, -2.5, 3.25, f32::MIN_POSITIVE, 0.0, 7.0])),
            ("a.bias".to_string(), NamedTensor::new(vec![2], vec![0.1, -0.2])),
        ]);
        write_weights(&tensors, &path).unwrap();
        assert_eq!(read_weights(&path).unwrap(), tensors);
    }

    #[test]
    fn half_precision_values_convert_exactly() {
        for (bits, want) in [(0x3c00u16, 1.0f32), (0xc000, -2.0), (0x3555, 0.333_251_95), (0x0001, 5.960_464_5e-8), (0x8001, -5.960_464_5e-8), (0x7bff, 65504.0), (0x0000, 0.0)] {
            assert_eq!(f16_to_f32(bits), want, "{bits:#06x}");
        }
        assert!(f16_to_f32(0x7c00).is_infinite() && f16_to_f32(0x7e00).is_nan());
    }

    #[test]
    fn a_file_that_is_not_safetensors_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.safetensors");
        std::fs::write(&path, b"not a safetensors file at all").unwrap();
        let message = read_weights(&path).unwrap_err().to_string();
        assert!(message.contains("bad.safetensors") && message.contains("not a safetensors file"), "{message}");
    }
}
