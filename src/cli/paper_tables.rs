//! `covsim paper-tables`: results/paper-tables.md from a geometric suite and an execution suite
//! (`make paper-tables` runs both first).

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use covsim::report::bar_chart::draw_bar_grid;
use covsim::report::paper_tables::paper_tables_chart;
use covsim::report::paper_tables_markdown;
use covsim::suite::{SuiteStamp, read_aggregates};

#[derive(Debug, Args)]
pub struct PaperTablesArgs {
    /// Output folder of the geometric suite (suites/paper.toml).
    #[arg(long, default_value = "results/paper")]
    geometric: PathBuf,
    /// Output folder of the execution suite (suites/paper-execution.toml).
    #[arg(long, default_value = "results/paper-execution")]
    execution: PathBuf,
    /// The Markdown file to write (and beside it, the same name with .png, the chart).
    #[arg(long, default_value = "results/paper-tables.md")]
    out: PathBuf,
}

fn stamp(dir: &Path) -> anyhow::Result<SuiteStamp> {
    let file = dir.join("suite.json");
    let text = std::fs::read_to_string(&file).with_context(|| format!("{}: run the suite first", file.display()))?;
    serde_json::from_str(&text).with_context(|| file.display().to_string())
}

fn describe(dir: &Path, s: &SuiteStamp) -> String {
    let parts = match (&s.config.parts.data, s.config.parts.per_category) {
        (Some(d), Some(n)) => format!("the first {n} test parts per category of `{d}`"),
        (Some(d), None) => format!("the test split of `{d}`"),
        (None, _) => format!("{} procedural parts", s.config.parts.procedural.len()),
    };
    let sources: Vec<String> = s.config.sources.iter().map(|x| format!("`{}`", x.name)).collect();
    format!(
        "- `{}`: {parts}, seeds {:?}, execution {}, sources {}\n",
        dir.display(),
        s.config.seeds,
        if s.config.execution { "on" } else { "off" },
        sources.join(", ")
    )
}

pub fn run(a: &PaperTablesArgs) -> anyhow::Result<()> {
    let geometric = read_aggregates(&a.geometric.join("aggregate.json"))?;
    let execution = read_aggregates(&a.execution.join("aggregate.json"))?;
    let header = format!(
        "Made by `make paper-tables` (`covsim suite` on suites/paper.toml and suites/paper-execution.toml, then\n\
         `covsim paper-tables`). Cells are mean ± std over seeds of the per-seed mean over parts; ours are\n\
         measured on covsim's procedural benchmark (`covsim dataset generate --seed 0`), the paper's are copied\n\
         from its tables (its own benchmark).\n\n{}{}\n\
         Coverage in Tables I and II is the area-weighted coverage (the paper's Table I values match its\n\
         Tables III/IV area column); PCD is the ×1e4 mean form against the expert path; smoothness is the\n\
         paper's jerk. \"n\" is parts × seeds. Execution-aware columns: share of the area with a dry film ≥ 25 µm\n\
         and within 50 ± 15 µm, the paper's jerk of the executed path, simulation steps with the robot\n\
         touching the part while painting, share of poses the IK reached, share of cases whose execution\n\
         verdict (robot and film) is PASS.\n\n",
        describe(&a.geometric, &stamp(&a.geometric)?),
        describe(&a.execution, &stamp(&a.execution)?),
    );
    let text = paper_tables_markdown(&header, &geometric, &execution);
    covsim::atomic_write::write_atomically(&a.out, |w| write!(w, "{text}")).with_context(|| a.out.display().to_string())?;
    let png = a.out.with_extension("png");
    draw_bar_grid(&paper_tables_chart(&geometric))
        .map_err(|e| covsim::report::figure::draw_error(&png, e))?
        .write_png(&png)?;
    println!("wrote {} and {}", a.out.display(), png.display());
    Ok(())
}
