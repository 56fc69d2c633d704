//! candle variables seen as one flat buffer, so that networks trained through candle's
//! autograd (the baselines) share the flat AdamW and the seeded initialisation of the
//! hand-differentiated denoiser.

use std::collections::HashMap;

use candle_core::backprop::GradStore;
use candle_core::{Result, Tensor, Var};
use candle_nn::VarMap;

use super::denoiser::ParamLayout;

/// The variables of a `VarMap`, sorted by name, and their flat layout.
pub struct FlatVars {
    vars: Vec<(String, Var)>,
    layout: ParamLayout,
}

fn param_error(e: super::denoiser::ParamError) -> candle_core::Error {
    candle_core::Error::Msg(e.to_string())
}

impl FlatVars {
    /// The variables of `varmap` (sorted by name).
    pub fn new(varmap: &VarMap) -> Self {
        let data = varmap.data().lock().expect("the var map is not poisoned");
        let mut vars: Vec<(String, Var)> = data.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        let layout = ParamLayout::from_shapes(vars.iter().map(|(n, v)| (n.clone(), v.dims().to_vec())));
        Self { vars, layout }
    }

    /// The flat layout.
    pub fn layout(&self) -> &ParamLayout {
        &self.layout
    }

    /// Sets every variable from `values`.
    pub fn set(&self, values: &[f32]) -> Result<()> {
        let tensors = self.layout.to_tensors(values, "")?;
        for (name, var) in &self.vars {
            var.set(&tensors[name])?;
        }
        Ok(())
    }

    /// The gradient of every variable (zero where the loss does not depend on it).
    pub fn gradient(&self, grads: &GradStore) -> Result<Vec<f32>> {
        let map: HashMap<String, Tensor> = self
            .vars
            .iter()
            .map(|(n, v)| Ok((n.clone(), grads.get(v).cloned().map_or_else(|| v.zeros_like(), Ok)?)))
            .collect::<Result<_>>()?;
        self.layout.from_tensors(&map, "").map_err(param_error)
    }

    /// The weights by name, for a safetensors file.
    pub fn tensors(&self) -> HashMap<String, Tensor> {
        self.vars.iter().map(|(k, v)| (k.clone(), v.as_tensor().clone())).collect()
    }
}
