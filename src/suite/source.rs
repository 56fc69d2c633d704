//! A suite's path sources (`[[sources]]`): the expert, the policy and its variants, trained
//! regressors, and path files of another planner.

use serde::{Deserialize, Serialize};

use crate::dataset::Category;
use crate::policy::GuidedOptions;
use crate::speed_plan::SpeedPlanOptions;

/// Where a source's paths come from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum SourceKind {
    /// The expert raster planner (the part's demonstration). A struct variant, though it has no
    /// keys: serde ignores unknown keys after a unit variant of a flattened tagged enum.
    Expert {},
    /// The diffusion policy.
    Policy {
        /// Model folder, relative to the suite file.
        model: String,
        /// DDIM steps K.
        #[serde(default = "k_default")]
        ddim_steps: usize,
        /// History given to the network: the previous token (the paper) or zeros (ablation).
        #[serde(default)]
        history: HistoryMode,
    },
    /// The Multi-Path variant: several policy samples, the one with the best geometric
    /// coverage kept (no ground truth involved).
    Multipath {
        /// Model folder, relative to the suite file.
        model: String,
        /// DDIM steps K.
        #[serde(default = "k_default")]
        ddim_steps: usize,
        /// Candidates per part.
        #[serde(default = "candidates_default")]
        candidates: usize,
    },
    /// Coverage-aware planning (`covdiff-guided`): candidates at every chunk scored on the
    /// part's mesh, the best continued, points projected onto the surface (`policy::guided`).
    Guided {
        /// Model folder, relative to the suite file.
        model: String,
        /// DDIM steps K.
        #[serde(default = "k_default")]
        ddim_steps: usize,
        /// Candidates per chunk.
        #[serde(default = "candidates_default")]
        candidates: usize,
        /// Largest move of a planned pose onto the surface in the repair, mm [default: the
        /// guided planner's, as `covsim eval --max-repair-mm`].
        #[serde(default)]
        max_repair_mm: Option<f64>,
        /// Restarts of the policy where the path has left the film thin [default: the guided
        /// planner's, 24; 0: none; as `covsim eval --fill-restarts`].
        #[serde(default = "fill_restarts_default")]
        fill_restarts: usize,
        /// Leave out a kept pose that would lay less than this share of its paint on film under
        /// the target [default: the guided planner's, 0.3; 0: none; as `covsim eval
        /// --repaint-min-useful`].
        #[serde(default = "repaint_min_useful_default")]
        repaint_min_useful: f64,
        /// Carry strokes' ends and turns back at the part's edges past them [default: the
        /// guided planner's, false; as `covsim eval --edge-leads` when true].
        #[serde(default = "edge_leads_default")]
        edge_leads: bool,
        /// Largest turn of a pose's spray axis about its deposit point that clears the gun
        /// body, degrees [default: the guided planner's, 5; 0: none; as `covsim eval
        /// --max-reaim-deg`].
        #[serde(default = "max_reaim_deg_default")]
        max_reaim_deg: f64,
        /// Keep a restart's chunk only if the repair rejects at most this share of its poses
        /// [default: the guided planner's, 0.8 (0.5 until stop 52); as `covsim eval
        /// --fill-max-rejected`].
        #[serde(default = "fill_max_rejected_default")]
        fill_max_rejected: f64,
    },
    /// A trained pose or segment regressor (Point-Wise, PaintNet-style).
    Regressor {
        /// Model folder, relative to the suite file.
        model: String,
        /// Order the predicted segments (PaintNet's stitching) or keep the output order
        /// [default: the model's setting: Point-Wise unordered, PaintNet ordered].
        #[serde(default)]
        order: Option<bool>,
    },
    /// Path files of another planner: `{dir}/{category}/{id}.{ext}` (`id` as in the dataset,
    /// five digits for procedural parts), part frame.
    Files {
        /// Folder, relative to the suite file.
        dir: String,
        /// Extension (format).
        #[serde(default = "txt")]
        ext: String,
    },
}

impl SourceKind {
    /// The model folder of a source that plans with a trained model (relative to the suite
    /// file); none for the expert and path files.
    pub fn model_folder(&self) -> Option<&str> {
        match self {
            Self::Policy { model, .. } | Self::Multipath { model, .. } | Self::Guided { model, .. } | Self::Regressor { model, .. } => Some(model),
            Self::Expert {} | Self::Files { .. } => None,
        }
    }

    /// The guided planner's settings of a `kind = "guided"` source, its keys over the
    /// planner's defaults (the gun is the scene's, set per case); none for other kinds.
    pub fn guided_options(&self) -> Option<GuidedOptions> {
        let Self::Guided { candidates, max_repair_mm, fill_restarts, repaint_min_useful, edge_leads, max_reaim_deg, fill_max_rejected, .. } = *self else {
            return None;
        };
        let defaults = GuidedOptions::default();
        Some(GuidedOptions {
            candidates,
            max_repair_m: max_repair_mm.map_or(defaults.max_repair_m, |mm| mm * 1e-3),
            fill_restarts,
            repaint_min_useful,
            edge_leads,
            max_reaim_deg,
            fill_max_rejected,
            ..defaults
        })
    }
}

fn k_default() -> usize {
    100
}

fn candidates_default() -> usize {
    4
}

fn edge_leads_default() -> bool {
    GuidedOptions::default().edge_leads
}

fn max_reaim_deg_default() -> f64 {
    GuidedOptions::default().max_reaim_deg
}

fn fill_max_rejected_default() -> f64 {
    GuidedOptions::default().fill_max_rejected
}

fn fill_restarts_default() -> usize {
    crate::policy::GuidedOptions::default().fill_restarts
}

fn repaint_min_useful_default() -> f64 {
    crate::policy::GuidedOptions::default().repaint_min_useful
}

fn txt() -> String {
    "txt".into()
}

/// The history condition at planning time.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum HistoryMode {
    /// The last token generated (the paper).
    #[default]
    Previous,
    /// Zeros in place of every history (Table IV's ablation).
    Zeros,
}

/// A path source of a suite. (Unknown keys are refused by [`SourceKind`]; serde's flatten
/// cannot also deny them here.)
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SourceConfig {
    /// Its name in rows and tables.
    pub name: String,
    /// Only parts of these categories [default: every part] (a model trained on one category).
    #[serde(default)]
    pub categories: Vec<Category>,
    /// Re-time every path's strokes with a speed plan before it is executed
    /// ([`crate::speed_plan`], as `covsim eval --speed-plan`), any kind of source [default: a
    /// guided source's yes, as `covsim eval --planner guided`, others' no]. Only executed suites
    /// plan speeds: the geometric metrics do not depend on them.
    #[serde(default)]
    pub speed_plan: Option<bool>,
    /// The least and largest share of the gun's flow the speed plan may spray a stroke at, as
    /// `[min, max]` (`covsim eval --flow-scale-range`) [default: `[0.5, 1]`; `[1, 1]`: the
    /// speed alone, as the plan was before the flow per stroke].
    #[serde(default)]
    pub flow_scale_range: Option<[f64; 2]>,
    /// Where its paths come from.
    #[serde(flatten)]
    pub kind: SourceKind,
}

impl SourceConfig {
    /// Whether an executed suite speed-plans this source's paths.
    pub fn speed_plans(&self) -> bool {
        self.speed_plan.unwrap_or(matches!(self.kind, SourceKind::Guided { .. }))
    }

    /// The options of this source's speed plan.
    pub fn speed_plan_options(&self) -> SpeedPlanOptions {
        let defaults = SpeedPlanOptions::default();
        let [min_flow_scale, max_flow_scale] = self.flow_scale_range.unwrap_or([defaults.min_flow_scale, defaults.max_flow_scale]);
        SpeedPlanOptions { min_flow_scale, max_flow_scale, ..defaults }
    }

    /// Whether every seed gives the same path (only the first seed is run).
    pub fn deterministic(&self) -> bool {
        matches!(self.kind, SourceKind::Expert {} | SourceKind::Files { .. })
    }
}
