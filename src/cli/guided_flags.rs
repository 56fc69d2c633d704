//! The guided planner's flags, one definition flattened into `plan`, `eval` and `validate`
//! (each takes the candidates per chunk its own way: `--guided N` or `--candidates N`).

use clap::Args;
use covsim::policy::GuidedOptions;

/// The id of the flags' group: `plan` and `validate` make it require `--guided`.
pub const GROUP: &str = "guided_flags";

/// The guided planner's settings a user may change (docs/guided.md); every default is
/// `GuidedOptions::default()`'s.
#[derive(Debug, Clone, Args)]
#[group(id = GROUP, multiple = true)]
#[command(next_help_heading = "Guided planner (plan and validate: with --guided N; eval: with --planner guided)")]
pub struct GuidedFlags {
    /// The largest move of a planned pose onto the surface, mm; poses farther off are rejected.
    #[arg(long, default_value_t = GuidedOptions::default().max_repair_m * 1e3)]
    pub max_repair_mm: f64,
    /// The largest turn of a pose's spray axis about its deposit point to clear the gun body,
    /// degrees (0: none); poses it does not clear are rejected.
    #[arg(long, default_value_t = GuidedOptions::default().max_reaim_deg)]
    pub max_reaim_deg: f64,
    /// Restarts of the policy where the path has left the film thin (0: the path as the policy
    /// ends it).
    #[arg(long, default_value_t = GuidedOptions::default().fill_restarts)]
    pub fill_restarts: usize,
    /// A restart's chunk is kept only if the repair rejects at most this share of its poses.
    #[arg(long, default_value_t = GuidedOptions::default().fill_max_rejected)]
    pub fill_max_rejected: f64,
    /// Leave out a pose that would lay less than this share of its paint on film under the
    /// target, the gun off there (0: none).
    #[arg(long, default_value_t = GuidedOptions::default().repaint_min_useful)]
    pub repaint_min_useful: f64,
    /// Passes of the stroke smoothing after planning (0: none; each pose moves at most
    /// --max-repair-mm).
    #[arg(long, default_value_t = GuidedOptions::default().smooth_passes)]
    pub smooth_passes: usize,
    /// The smoothing leaves the spacing between neighbouring passes as the network planned it
    /// (by default it moves a pass across towards the raster's spacing, within --max-repair-mm).
    #[arg(long)]
    pub no_stroke_spacing: bool,
    /// Paint the strokes in the order planned (by default they are reordered to shorten the
    /// moves between them: restarts on thin film beside the strokes they lie near).
    #[arg(long)]
    pub keep_stroke_order: bool,
    /// Carry strokes' ends near the part's edges past them and cut turns back there, the gun
    /// off (by default they stay as planned).
    #[arg(long)]
    pub edge_leads: bool,
}

impl GuidedFlags {
    /// The first flag set to other than its default (`--max-repair-mm`), if any: `eval` refuses
    /// one without `--planner guided`, where it would change nothing.
    pub fn changed_flag(&self) -> Option<&'static str> {
        let d = GuidedOptions::default();
        let changed = [
            ("--max-repair-mm", self.max_repair_mm != d.max_repair_m * 1e3),
            ("--max-reaim-deg", self.max_reaim_deg != d.max_reaim_deg),
            ("--fill-restarts", self.fill_restarts != d.fill_restarts),
            ("--fill-max-rejected", self.fill_max_rejected != d.fill_max_rejected),
            ("--repaint-min-useful", self.repaint_min_useful != d.repaint_min_useful),
            ("--smooth-passes", self.smooth_passes != d.smooth_passes),
            ("--no-stroke-spacing", self.no_stroke_spacing),
            ("--keep-stroke-order", self.keep_stroke_order),
            ("--edge-leads", self.edge_leads),
        ];
        changed.into_iter().find(|c| c.1).map(|c| c.0)
    }

    /// The guided planner's options for these flags and `candidates` per chunk on top of
    /// `base` (the settings a command sets itself), checked.
    pub fn options(&self, candidates: usize, base: GuidedOptions) -> anyhow::Result<GuidedOptions> {
        let options = GuidedOptions {
            candidates,
            max_repair_m: self.max_repair_mm * 1e-3,
            max_reaim_deg: self.max_reaim_deg,
            fill_restarts: self.fill_restarts,
            fill_max_rejected: self.fill_max_rejected,
            repaint_min_useful: self.repaint_min_useful,
            smooth_passes: self.smooth_passes,
            stroke_spacing: !self.no_stroke_spacing,
            sequence_strokes: !self.keep_stroke_order,
            edge_leads: self.edge_leads,
            ..base
        };
        options.check().map_err(|e| {
            // The repair's bound is checked in metres; name it as given.
            let given = if e.key == "max_repair_mm" { self.max_repair_mm } else { e.value };
            match e.key {
                // `plan` and `validate` take the candidates as `--guided N`, `eval` as `--candidates N`.
                "candidates" => anyhow::anyhow!("the guided planner needs at least one candidate per chunk (--guided / --candidates), got 0"),
                key => anyhow::anyhow!("--{} {given}: must be {}", key.replace('_', "-"), e.range),
            }
        })?;
        Ok(options)
    }
}

#[cfg(test)]
mod tests {
    use clap::{Args, Command, FromArgMatches};

    use super::GuidedFlags;

    /// `changed_flag` names every flag of the struct set off its default (a flag added without
    /// its line there would pass `eval` unrefused), and none at the defaults.
    #[test]
    fn every_flag_off_its_default_is_named() {
        let command = GuidedFlags::augment_args(Command::new("t"));
        let parse = |args: &[&str]| GuidedFlags::from_arg_matches(&command.clone().try_get_matches_from(args).unwrap()).unwrap();
        assert_eq!(parse(&["t"]).changed_flag(), None);
        for arg in command.get_arguments() {
            let flag = format!("--{}", arg.get_long().unwrap());
            // 7 is off every numeric default and parses as a count or a number.
            let args: Vec<&str> = if arg.get_action().takes_values() { vec!["t", &flag, "7"] } else { vec!["t", &flag] };
            assert_eq!(parse(&args).changed_flag(), Some(flag.as_str()), "{args:?}");
        }
    }
}
