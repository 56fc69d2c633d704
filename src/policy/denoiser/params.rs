//! The denoiser's parameters as one flat f32 buffer: every tensor is a named slot of it, in
//! candle's shapes and layouts (`Linear` (out, in), `Conv1d` (out, in, kernel)), so the
//! safetensors files of models and checkpoints keep their names and shapes, and the optimiser,
//! the EMA and the gradient are single loops over one buffer.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::policy::weights_file::{NamedTensor, NamedTensors};

/// Where one tensor lies in the flat buffer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Slot {
    offset: usize,
    len: usize,
}

impl Slot {
    /// The tensor's values in `buffer`.
    pub(crate) fn of<'a>(&self, buffer: &'a [f32]) -> &'a [f32] {
        &buffer[self.offset..self.offset + self.len]
    }

    /// The tensor's values in `buffer`, writable.
    pub(crate) fn of_mut<'a>(&self, buffer: &'a mut [f32]) -> &'a mut [f32] {
        &mut buffer[self.offset..self.offset + self.len]
    }
}

/// One named tensor.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamEntry {
    /// Its name, as candle's `VarBuilder` paths spell it (`unet.down0.block0.film.weight`).
    pub name: String,
    /// Its shape.
    pub shape: Vec<usize>,
    slot: Slot,
}

/// The names, shapes and places of all parameters, in the order the network declared them.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ParamLayout {
    entries: Vec<ParamEntry>,
    len: usize,
}

/// A name prefix while the network declares its parameters (candle's `vb.pp`).
pub(crate) struct Scope<'a> {
    layout: &'a mut ParamLayout,
    prefix: String,
}

impl<'a> Scope<'a> {
    pub(crate) fn root(layout: &'a mut ParamLayout) -> Self {
        Self {
            layout,
            prefix: String::new(),
        }
    }

    /// The scope `name` inside this one.
    pub(crate) fn pp(&mut self, name: impl AsRef<str>) -> Scope<'_> {
        let prefix = if self.prefix.is_empty() {
            name.as_ref().to_string()
        } else {
            format!("{}.{}", self.prefix, name.as_ref())
        };
        Scope {
            layout: self.layout,
            prefix,
        }
    }

    /// Declares the tensor `name` of `shape` in this scope.
    pub(crate) fn param(&mut self, name: &str, shape: &[usize]) -> Slot {
        let len = shape.iter().product();
        let slot = Slot {
            offset: self.layout.len,
            len,
        };
        self.layout.len += len;
        self.layout.entries.push(ParamEntry {
            name: format!("{}.{name}", self.prefix),
            shape: shape.to_vec(),
            slot,
        });
        slot
    }
}

/// A tensor the layout expects that a file does not hold, or holds in another shape.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    /// Not in the file.
    #[error("missing tensor {name}")]
    Missing {
        /// The tensor.
        name: String,
    },
    /// In the file with another shape.
    #[error("tensor {name} has shape {found:?}, the network needs {expected:?}")]
    Shape {
        /// The tensor.
        name: String,
        /// What the file has.
        found: Vec<usize>,
        /// What the config implies.
        expected: Vec<usize>,
    },
}

impl ParamEntry {
    /// Where its values lie in the flat buffer.
    pub fn range(&self) -> std::ops::Range<usize> {
        self.slot.offset..self.slot.offset + self.slot.len
    }
}

impl ParamLayout {
    /// The number of parameters.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The tensors in declaration order.
    pub fn entries(&self) -> &[ParamEntry] {
        &self.entries
    }

    /// The values of `buffer` as named tensors under `prefix` (for safetensors files).
    pub fn to_tensors(&self, buffer: &[f32], prefix: &str) -> NamedTensors {
        self.entries
            .iter()
            .map(|e| (format!("{prefix}{}", e.name), NamedTensor::new(e.shape.clone(), e.slot.of(buffer).to_vec())))
            .collect()
    }

    /// A flat buffer filled from the tensors named `prefix` + name in `tensors`.
    pub fn from_tensors(&self, tensors: &NamedTensors, prefix: &str) -> Result<Vec<f32>, ParamError> {
        // Every name and shape first: the buffer is allocated only for a layout the file holds.
        for e in &self.entries {
            let name = format!("{prefix}{}", e.name);
            let t = tensors.get(&name).ok_or_else(|| ParamError::Missing { name: name.clone() })?;
            if t.shape != e.shape {
                return Err(ParamError::Shape {
                    name,
                    found: t.shape.clone(),
                    expected: e.shape.clone(),
                });
            }
        }
        let mut buffer = vec![0.0; self.len];
        for e in &self.entries {
            e.slot.of_mut(&mut buffer).copy_from_slice(&tensors[&format!("{prefix}{}", e.name)].values);
        }
        Ok(buffer)
    }

    /// Seeded initial values: tensors of rank ≥ 2 uniform in ±1/√fan_in, drawn in the order of
    /// their sorted names; norm weights one; every other vector (biases) zero.
    pub fn initial_values(&self, seed: u64) -> Vec<f32> {
        let mut buffer = vec![0.0; self.len];
        let mut sorted: Vec<&ParamEntry> = self.entries.iter().collect();
        sorted.sort_by(|a, b| a.name.cmp(&b.name));
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for e in sorted {
            let values = e.slot.of_mut(&mut buffer);
            if e.shape.len() >= 2 {
                let fan_in: usize = e.shape[1..].iter().product();
                let bound = 1.0 / (fan_in as f64).sqrt();
                values.iter_mut().for_each(|v| *v = rng.random_range(-bound..bound) as f32);
            } else if e.name.contains("norm") && e.name.ends_with(".weight") {
                values.fill(1.0);
            }
        }
        buffer
    }
}

impl ParamLayout {
    /// A layout of the given tensors, in that order (for networks declared elsewhere, such as
    /// the baselines).
    pub fn from_shapes(shapes: impl IntoIterator<Item = (String, Vec<usize>)>) -> Self {
        let mut layout = Self::default();
        for (name, shape) in shapes {
            let len = shape.iter().product();
            layout.entries.push(ParamEntry {
                name,
                shape,
                slot: Slot { offset: layout.len, len },
            });
            layout.len += len;
        }
        layout
    }

    /// A buffer of this layout from `buffer`, laid out by `other`: a tensor of the same name and
    /// shape is copied; a convolution weight (out, in, k) that reads more input channels here
    /// gets the old weights on its first input channels and zeros on the new ones; a tensor
    /// `other` lacks starts at zero. For the networks here, whose added paths (the surface
    /// features, the direct path) are sums of such tensors, the widened network then computes
    /// what `other`'s did: a warm start that adds them starts from the old model's output.
    pub fn widened_from(&self, other: &ParamLayout, buffer: &[f32]) -> Result<Vec<f32>, ParamError> {
        let mut out = vec![0.0; self.len];
        for e in &self.entries {
            let Some(old) = other.entries.iter().find(|o| o.name == e.name) else {
                continue;
            };
            let src = old.slot.of(buffer);
            let dst = e.slot.of_mut(&mut out);
            if old.shape == e.shape {
                dst.copy_from_slice(src);
            } else if let (&[o, i_old, k], &[o2, i_new, k2]) = (&old.shape[..], &e.shape[..]) && o == o2 && k == k2 && i_new > i_old {
                for (row_new, row_old) in dst.chunks_mut(i_new * k).zip(src.chunks(i_old * k)) {
                    row_new[..i_old * k].copy_from_slice(row_old);
                }
            } else {
                return Err(ParamError::Shape {
                    name: e.name.clone(),
                    found: old.shape.clone(),
                    expected: e.shape.clone(),
                });
            }
        }
        Ok(out)
    }

    /// The values of tensor `name` in `buffer`.
    pub fn values<'a>(&self, buffer: &'a [f32], name: &str) -> Option<&'a [f32]> {
        self.entries.iter().find(|e| e.name == name).map(|e| e.slot.of(buffer))
    }
}
