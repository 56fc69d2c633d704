//! The candle column of `covsim bench policy`: the same network through candle's autograd,
//! what covsim trained with before its hand-differentiated engine. Built with the
//! `candle-reference` feature (`cargo run --release --features candle-reference -- bench
//! policy`); without it [`CandleReference::new`] gives none and the column stays empty.

#[cfg(feature = "candle-reference")]
pub(super) use with_candle::CandleReference;
#[cfg(not(feature = "candle-reference"))]
pub(super) use without_candle::CandleReference;

#[cfg(not(feature = "candle-reference"))]
mod without_candle {
    use crate::policy::train::NoisedBatch;
    use crate::policy::{Policy, PolicyError};

    /// No candle in this build: no value of this type exists.
    pub(in crate::bench) enum CandleReference {}

    impl CandleReference {
        /// None: this build has no candle.
        pub(in crate::bench) fn new(_: &Policy) -> Result<Option<Self>, PolicyError> {
            Ok(None)
        }

        pub(in crate::bench) fn time_steps(&self, _: &Policy, _: &NoisedBatch, _: usize) -> Result<f64, PolicyError> {
            match *self {}
        }

        pub(in crate::bench) fn time_calls(&self, _: &Policy, _: usize, _: usize) -> Result<f64, PolicyError> {
            match *self {}
        }
    }
}

#[cfg(feature = "candle-reference")]
mod with_candle {
    use std::time::Instant;

    use candle_core::{DType, Device, Tensor};
    use candle_nn::VarBuilder;

    use super::super::policy::ms_since;
    use crate::policy::network;
    use crate::policy::tokens::TOKEN_DIM;
    use crate::policy::train::NoisedBatch;
    use crate::policy::{Policy, PolicyError};

    /// The candle network on a model's weights.
    pub(in crate::bench) struct CandleReference {
        net: network::Denoiser,
    }

    impl CandleReference {
        /// The network of `policy` in candle (always built with this feature).
        pub(in crate::bench) fn new(policy: &Policy) -> Result<Option<Self>, PolicyError> {
            let ctx = PolicyError::candle("policy benchmark: candle network");
            let layout = policy.denoiser.network().layout();
            let vars = network::var_map(&layout.to_tensors(policy.denoiser.params(), "")).map_err(ctx)?;
            let net = network::Denoiser::new(&policy.config, VarBuilder::from_varmap(&vars, DType::F32, &Device::Cpu))
                .map_err(PolicyError::candle("candle network"))?;
            Ok(Some(Self { net }))
        }

        /// Forward, loss and backward of `batch` (no optimiser), ms per step.
        pub(in crate::bench) fn time_steps(&self, policy: &Policy, batch: &NoisedBatch, steps: usize) -> Result<f64, PolicyError> {
            time_candle_steps(&self.net, policy, batch, steps)
        }

        /// One denoiser call at batch `n`, ms.
        pub(in crate::bench) fn time_calls(&self, policy: &Policy, n: usize, calls: usize) -> Result<f64, PolicyError> {
            time_candle_calls(&self.net, policy, n, calls)
        }
    }

    /// candle: forward, loss and backward of `batch` (no optimiser), ms per step.
    fn time_candle_steps(net: &network::Denoiser, policy: &Policy, batch: &NoisedBatch, steps: usize) -> Result<f64, PolicyError> {
        let ctx = |what: &'static str| PolicyError::candle(format!("candle reference: {what}"));
        let dev = Device::Cpu;
        let (chunks, h, n) = (batch.steps.len(), policy.config.chunk_tokens, policy.config.points);
        let started = Instant::now();
        for _ in 0..steps {
            let points = Tensor::from_slice(&batch.points, (batch.parts, n, 3), &dev).map_err(ctx("points"))?;
            let index = Tensor::from_slice(&batch.part_of_chunk, chunks, &dev).map_err(ctx("index"))?;
            let g = net.encode_geometry(&points).and_then(|g| g.index_select(&index, 0)).map_err(ctx("geometry"))?;
            let x = Tensor::from_slice(&batch.noisy, (chunks, TOKEN_DIM, h), &dev).map_err(ctx("x"))?;
            let t = Tensor::from_slice(&batch.steps, chunks, &dev).map_err(ctx("t"))?;
            let hist = Tensor::from_slice(&batch.history, (chunks, TOKEN_DIM), &dev).map_err(ctx("history"))?;
            let target = Tensor::from_slice(&batch.clean, (chunks, TOKEN_DIM, h), &dev).map_err(ctx("target"))?;
            let local = local_tensor(&batch.local, chunks, policy.config.local_points).map_err(ctx("local"))?;
            let loss = net
                .forward(&x, &t, &g, &hist, local.as_ref())
                .and_then(|o| (o - target)?.sqr()?.mean_all())
                .map_err(ctx("forward"))?;
            std::hint::black_box(loss.backward().map_err(ctx("backward"))?);
        }
        Ok(ms_since(started, steps))
    }

    /// candle: one denoiser call at batch `n`, ms.
    fn time_candle_calls(net: &network::Denoiser, policy: &Policy, n: usize, calls: usize) -> Result<f64, PolicyError> {
        let ctx = PolicyError::candle("candle reference call");
        let dev = Device::Cpu;
        let h = policy.config.chunk_tokens;
        let x = Tensor::randn(0f32, 1.0, (n, TOKEN_DIM, h), &dev).map_err(ctx)?;
        let t = Tensor::full(50f32, n, &dev).map_err(PolicyError::candle("steps"))?;
        let g = Tensor::zeros((n, policy.config.geometry_dim), DType::F32, &dev).map_err(PolicyError::candle("geometry"))?;
        let hist = Tensor::zeros((n, TOKEN_DIM), DType::F32, &dev).map_err(PolicyError::candle("history"))?;
        let local = local_tensor(&vec![0.0; n * 3 * policy.config.local_points], n, policy.config.local_points)
            .map_err(PolicyError::candle("local"))?;
        net.forward(&x, &t, &g, &hist, local.as_ref()).map_err(PolicyError::candle("warm-up"))?;
        let started = Instant::now();
        for _ in 0..calls {
            std::hint::black_box(net.forward(&x, &t, &g, &hist, local.as_ref()).map_err(PolicyError::candle("call"))?);
        }
        Ok(ms_since(started, calls))
    }

    /// Local patches (rows, points, 3) as a tensor; none without local geometry.
    fn local_tensor(local: &[f32], rows: usize, points: usize) -> candle_core::Result<Option<Tensor>> {
        (points > 0).then(|| Tensor::from_slice(local, (rows, points, 3), &Device::Cpu)).transpose()
    }
}
